//! What a reader skipped in a damaged bag: [`Damage`] items, collected in a [`DamageReport`].
//!
//! Damage that the reader can read past (a chunk with a bad CRC, an unusable summary, bytes that
//! are not a record) is not an error of the message iterator: the iterator goes on with the next
//! good record and the damage is recorded here, so that a caller can report it and tell a partial
//! result from a complete one. Damage that ends a file (it is cut short) is also an error item of
//! the iterator ([`crate::BagError::Truncated`]) and is recorded here as well.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

/// What kind of damage was found, and so what the reader did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DamageKind {
    /// The MCAP summary / chunk index is unusable (bad CRC, inconsistent with the chunks it
    /// indexes): the file was read front to back instead. Loses no message by itself.
    SummaryIgnored,
    /// A chunk's records could not be trusted (CRC mismatch, decompression failure, a malformed
    /// record inside): the whole chunk was skipped, reading resumed at the next record.
    ChunkSkipped,
    /// Bytes that do not form a record (a damaged record length or opcode) were skipped up to the
    /// next plausible record.
    BytesSkipped,
    /// A chunk record's framing was damaged and repaired from the chunk's own header, confirmed
    /// by the record that follows: a record length that disagrees with the header, or an opcode
    /// that is not "chunk" on a record holding a consistent chunk header (then read as a chunk,
    /// its CRC checking the records). Loses no message.
    RecordRepaired,
    /// One message record could not be used (it names a channel no record declared).
    MessageSkipped,
    /// The file ends inside a record; everything before was read.
    Truncated,
    /// One SQLite row could not be read as a message (wrong column types, unreadable value).
    RowSkipped,
}

impl DamageKind {
    /// Whether this kind of damage may cost messages (everything except an ignored summary and a
    /// repaired record length).
    pub fn loses_messages(self) -> bool {
        !matches!(self, Self::SummaryIgnored | Self::RecordRepaired)
    }

    /// A short name for reports (`chunk skipped`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SummaryIgnored => "summary ignored",
            Self::ChunkSkipped => "chunk skipped",
            Self::BytesSkipped => "bytes skipped",
            Self::RecordRepaired => "record repaired",
            Self::MessageSkipped => "message skipped",
            Self::Truncated => "truncated",
            Self::RowSkipped => "row skipped",
        }
    }
}

/// One damaged region of one storage file and what the reader did about it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The storage file.
    pub path: PathBuf,
    /// What was found and done.
    pub kind: DamageKind,
    /// Where the damaged region starts in the file (for [`DamageKind::RowSkipped`]: the row id).
    pub offset_bytes: u64,
    /// How many bytes were skipped from `offset_bytes` (0 where nothing was skipped).
    pub length_bytes: u64,
    /// How many messages were lost there, where the file says (e.g. the message indexes after a
    /// skipped chunk); `None` when unknown.
    pub messages_lost: Option<u64>,
    /// What was wrong, in words (e.g. `chunk CRC mismatch: stored 0x1234abcd, computed ...`).
    pub reason: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.kind == DamageKind::RowSkipped {
            format!("row id {}", self.offset_bytes)
        } else if self.length_bytes > 0 {
            let end = self.offset_bytes.saturating_add(self.length_bytes);
            format!("bytes {}..{}", self.offset_bytes, end)
        } else {
            format!("byte {}", self.offset_bytes)
        };
        write!(
            f,
            "{}: {} at {what}",
            self.path.display(),
            self.kind.as_str()
        )?;
        match self.messages_lost {
            Some(n) if self.kind.loses_messages() => write!(f, " ({n} messages lost)")?,
            None if self.kind.loses_messages() => write!(f, " (messages lost: unknown)")?,
            _ => {}
        }
        write!(f, ": {}", self.reason)
    }
}

/// Every [`Damage`] a reader found so far, in the order found (each region once).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DamageReport {
    /// The damage items.
    pub items: Vec<Damage>,
}

impl DamageReport {
    /// No damage was found.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Whether some damage may have cost messages: the result of the read is partial.
    pub fn loses_messages(&self) -> bool {
        self.items.iter().any(|d| d.kind.loses_messages())
    }

    /// The sum of the known message losses (items with an unknown count add nothing; see
    /// [`DamageReport::has_unknown_losses`]).
    pub fn known_messages_lost(&self) -> u64 {
        self.items
            .iter()
            .filter(|d| d.kind.loses_messages())
            .filter_map(|d| d.messages_lost)
            .fold(0, u64::saturating_add)
    }

    /// Whether some item lost an unknown number of messages.
    pub fn has_unknown_losses(&self) -> bool {
        self.items
            .iter()
            .any(|d| d.kind.loses_messages() && d.messages_lost.is_none())
    }
}

/// The damage log a [`crate::BagReader`] shares with its message iterators.
#[derive(Debug, Clone, Default)]
pub(crate) struct DamageLog(Arc<Mutex<Vec<Damage>>>);

impl DamageLog {
    /// Records a damage item (once: a region found again by a later read is not added twice) and
    /// logs it when new.
    pub(crate) fn record(&self, damage: Damage) {
        let mut items = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        let seen = items.iter().any(|d| {
            d.path == damage.path
                && d.kind == damage.kind
                && d.offset_bytes == damage.offset_bytes
                && d.reason == damage.reason
        });
        if !seen {
            tracing::warn!(
                path = %damage.path.display(),
                kind = damage.kind.as_str(),
                offset_bytes = damage.offset_bytes,
                length_bytes = damage.length_bytes,
                messages_lost = ?damage.messages_lost,
                reason = %damage.reason,
                "damaged bag region"
            );
            items.push(damage);
        }
    }

    /// A copy of what was recorded so far.
    pub(crate) fn report(&self) -> DamageReport {
        let items = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        DamageReport {
            items: items.clone(),
        }
    }
}
