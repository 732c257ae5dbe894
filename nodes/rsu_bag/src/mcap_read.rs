//! Streaming MCAP reading (rosbag2 profile `ros2`, CDR messages) that reads past damage.
//!
//! Two paths, both with memory bounded by the largest chunk, never by the file:
//! - a file whose summary section is intact (summary CRC, and every chunk index entry agrees with
//!   the chunk header it points at) is read chunk by chunk through the chunk indexes, messages in
//!   log-time order, chunks with no wanted message never read;
//! - any other file (no summary, a cut file, a damaged summary) is read front to back, record by
//!   record, in file order (rosbag2 writes in arrival order, which is log-time order).
//!
//! Damage never stops either path early: a chunk whose CRC, decompression or records are bad is
//! skipped whole and reading resumes at the next record; bytes that are not a record (a damaged
//! length or opcode) are skipped up to the next plausible record. Each is recorded in the reader's
//! [`DamageLog`]. Only the end of a cut file ends the read with an error ([`BagError::Truncated`]),
//! after every complete message before the cut.
//!
//! Every size read from the file is checked against the bytes the file has before anything is
//! allocated, and decompression is capped at the chunk's declared size.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{ErrorKind, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::op;

use crate::damage::{Damage, DamageKind, DamageLog};
use crate::mcap_records::{ChannelRecord, ChunkIndex, SchemaRecord, Statistics, SummaryIndex};
use crate::{BagError, BagMessage, BagResult, MessageDefinition, ReadFilter, TopicInfo};

/// The magic at both ends of an MCAP file.
pub(crate) const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const MAGIC_BYTES: u64 = 8;
/// Records longer than this are treated as corruption (a damaged length field), not read.
const RECORD_LENGTH_LIMIT_BYTES: u64 = 1 << 30;
/// Opcode and length in front of every record.
const RECORD_PREFIX_BYTES: u64 = 9;
/// Footer record: prefix, summary start, summary offset start, summary CRC.
const FOOTER_RECORD_BYTES: u64 = RECORD_PREFIX_BYTES + 8 + 8 + 4;
/// Chunk body fields besides the compression name: start, end, uncompressed size, CRC, name
/// length, compressed size.
const CHUNK_FIXED_BYTES: u64 = 8 + 8 + 8 + 4 + 4 + 8;
/// Longer compression names are damage (the spec knows "", "zstd" and "lz4").
const MAX_COMPRESSION_NAME_BYTES: u64 = 16;
/// Message record body before the payload: channel id, sequence, log time, publish time.
const MESSAGE_HEADER_BYTES: usize = 2 + 4 + 8 + 8;
/// How much is read at a time while looking for the next record after damage.
const RESYNC_WINDOW_BYTES: u64 = 64 * 1024;
/// Message index region of one chunk read to count a skipped chunk's messages, at most.
const MESSAGE_INDEX_REGION_LIMIT_BYTES: u64 = 16 << 20;
/// Initial capacity reserved for a decompressed chunk at most (it grows with the real output).
const DECOMPRESS_RESERVE_BYTES: u64 = 16 << 20;

fn le_u16(b: &[u8], at: usize) -> Option<u16> {
    b.get(at..at + 2)?.try_into().ok().map(u16::from_le_bytes)
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)?.try_into().ok().map(u32::from_le_bytes)
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at + 8)?.try_into().ok().map(u64::from_le_bytes)
}

fn usize_of(n: u64) -> usize {
    usize::try_from(n).unwrap_or(usize::MAX)
}

/// Opcodes of the MCAP spec, plus the private range readers must skip.
fn known_opcode(opcode: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&opcode) || opcode >= 0x80
}

/// One MCAP storage file opened for reading, with its size and shape.
pub(crate) struct McapFile {
    path: PathBuf,
    file: File,
    len: u64,
    /// The file ends with the closing magic: a record running past `data_end` has a damaged
    /// length, while in a file without it the file was cut.
    complete: bool,
    /// Where the records end (before the closing magic of a complete file).
    data_end: u64,
}

impl McapFile {
    /// Opens `path` and checks the magic: a zero-byte file or one holding only the magic is
    /// [`BagError::EmptyFile`], a file not starting with the magic [`BagError::CorruptMcap`].
    pub(crate) fn open(path: &Path) -> BagResult<Self> {
        let file = File::open(path).map_err(|e| BagError::io(path, e))?;
        let len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let mut this = Self {
            path: path.to_path_buf(),
            file,
            len,
            complete: false,
            data_end: len,
        };
        if len == 0 {
            return Err(this.empty("0 bytes"));
        }
        let mut head = [0u8; 8];
        let head_len = usize_of(len.min(MAGIC_BYTES));
        this.read_at(0, &mut head[..head_len])?;
        if head[..head_len] != MCAP_MAGIC[..head_len] || len < MAGIC_BYTES {
            return Err(BagError::CorruptMcap {
                path: this.path.clone(),
                offset_bytes: 0,
                source: mcap::McapError::BadMagic,
            });
        }
        if len == MAGIC_BYTES {
            return Err(this.empty("only the 8-byte MCAP magic, no records"));
        }
        if len >= 2 * MAGIC_BYTES {
            let mut tail = [0u8; 8];
            this.read_at(len - MAGIC_BYTES, &mut tail)?;
            if &tail == MCAP_MAGIC {
                if len == 2 * MAGIC_BYTES {
                    return Err(this.empty("only the opening and closing MCAP magic, no records"));
                }
                this.complete = true;
                this.data_end = len - MAGIC_BYTES;
            }
        }
        Ok(this)
    }

    fn empty(&self, reason: &str) -> BagError {
        BagError::EmptyFile {
            path: self.path.clone(),
            reason: reason.to_owned(),
        }
    }

    /// Fills `buf` from `offset`; a read past the end of the file is [`BagError::Truncated`].
    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> BagResult<()> {
        self.file
            .seek(SeekFrom::Start(offset))
            .map_err(|e| BagError::io(&self.path, e))?;
        self.file.read_exact(buf).map_err(|e| match e.kind() {
            ErrorKind::UnexpectedEof => BagError::Truncated {
                path: self.path.clone(),
                offset_bytes: self.len,
            },
            _ => BagError::io(&self.path, e),
        })
    }

    /// Reads `n` bytes from `offset` into `out`, after checking that the file has them.
    fn read_vec_at(&mut self, offset: u64, n: u64, out: &mut Vec<u8>) -> BagResult<()> {
        if offset.checked_add(n).is_none_or(|end| end > self.len) {
            return Err(BagError::Truncated {
                path: self.path.clone(),
                offset_bytes: self.len,
            });
        }
        out.clear();
        out.resize(usize_of(n), 0);
        self.read_at(offset, out)
    }

    fn damage(&self, kind: DamageKind, offset_bytes: u64, length_bytes: u64) -> Damage {
        Damage {
            path: self.path.clone(),
            kind,
            offset_bytes,
            length_bytes,
            messages_lost: None,
            reason: String::new(),
        }
    }
}

/// The fields of a chunk record before its records.
#[derive(Debug, Clone, PartialEq, Eq)]
struct ChunkHead {
    message_start_time: u64,
    message_end_time: u64,
    uncompressed_size: u64,
    uncompressed_crc: u32,
    compression: String,
    compressed_size: u64,
    /// Body bytes before the records.
    head_len: u64,
}

impl ChunkHead {
    /// Parses the start of a chunk record body (at least the fixed fields and the name).
    fn parse(body: &[u8]) -> Result<Self, String> {
        let short = || format!("chunk header cut short ({} bytes)", body.len());
        let name_len = u64::from(le_u32(body, 28).ok_or_else(short)?);
        if name_len > MAX_COMPRESSION_NAME_BYTES {
            return Err(format!(
                "chunk compression name of {name_len} bytes (at most {MAX_COMPRESSION_NAME_BYTES})"
            ));
        }
        let name_end = 32 + usize_of(name_len);
        let compression = body.get(32..name_end).ok_or_else(short).and_then(|b| {
            String::from_utf8(b.to_vec()).map_err(|_| "compression name is not UTF-8".into())
        })?;
        if !matches!(compression.as_str(), "" | "zstd" | "lz4") {
            return Err(format!("unknown chunk compression {compression:?}"));
        }
        Ok(Self {
            message_start_time: le_u64(body, 0).ok_or_else(short)?,
            message_end_time: le_u64(body, 8).ok_or_else(short)?,
            uncompressed_size: le_u64(body, 16).ok_or_else(short)?,
            uncompressed_crc: le_u32(body, 24).ok_or_else(short)?,
            compressed_size: le_u64(body, name_end).ok_or_else(short)?,
            compression,
            head_len: CHUNK_FIXED_BYTES + name_len,
        })
    }

    /// The record length the header implies.
    fn record_len(&self) -> Option<u64> {
        self.head_len.checked_add(self.compressed_size)
    }

    /// Checks the sizes against the record that holds this header.
    fn check_sizes(&self, record_len: u64) -> Result<(), String> {
        if self.record_len() != Some(record_len) {
            return Err(format!(
                "chunk record of {record_len} bytes, its header says {} header bytes + compressed size {}",
                self.head_len, self.compressed_size
            ));
        }
        if self.uncompressed_size > RECORD_LENGTH_LIMIT_BYTES {
            return Err(format!(
                "uncompressed size {} above the {RECORD_LENGTH_LIMIT_BYTES}-byte limit",
                self.uncompressed_size
            ));
        }
        if self.compression.is_empty() && self.uncompressed_size != self.compressed_size {
            return Err(format!(
                "uncompressed chunk with compressed size {} and uncompressed size {}",
                self.compressed_size, self.uncompressed_size
            ));
        }
        Ok(())
    }
}

/// Decompresses (where compressed) and CRC-checks a chunk's records. Returns whether the records
/// are in `decoded` (else they are `stored` as is).
fn decode_chunk(head: &ChunkHead, stored: &[u8], decoded: &mut Vec<u8>) -> Result<bool, String> {
    let in_decoded = if head.compression.is_empty() {
        false
    } else {
        decompress(head, stored, decoded, false)?;
        if decoded.len() as u64 != head.uncompressed_size {
            return Err(format!(
                "chunk decompressed to {} bytes, its header says {}",
                decoded.len(),
                head.uncompressed_size
            ));
        }
        true
    };
    let records = if in_decoded { &decoded[..] } else { stored };
    let computed = crc32fast::hash(records);
    if head.uncompressed_crc != 0 && computed != head.uncompressed_crc {
        return Err(format!(
            "chunk CRC mismatch: stored {:#010x}, computed {computed:#010x}",
            head.uncompressed_crc
        ));
    }
    Ok(in_decoded)
}

/// Decompresses `stored` into `out`, never beyond the declared size (+1 byte, to notice a chunk
/// that decompresses to more). `partial`: keep what came out before an error (a cut chunk).
fn decompress(
    head: &ChunkHead,
    stored: &[u8],
    out: &mut Vec<u8>,
    partial: bool,
) -> Result<(), String> {
    out.clear();
    // Reserve what the stored bytes can plausibly give, not what a (possibly damaged) size field
    // claims; the buffer grows with the real output, which `take` caps at the declared size.
    let plausible = (stored.len() as u64).saturating_mul(8);
    out.reserve(usize_of(
        head.uncompressed_size
            .min(DECOMPRESS_RESERVE_BYTES)
            .min(plausible),
    ));
    let cap = head.uncompressed_size.saturating_add(u64::from(!partial));
    let result = match head.compression.as_str() {
        "zstd" => zstd::stream::read::Decoder::with_buffer(stored)
            .and_then(|d| d.take(cap).read_to_end(out)),
        "lz4" => lz4::Decoder::new(stored).and_then(|d| d.take(cap).read_to_end(out)),
        other => return Err(format!("unknown chunk compression {other:?}")),
    };
    match result {
        Ok(_) => Ok(()),
        Err(e) if partial => {
            tracing::debug!(error = %e, recovered_bytes = out.len(), "cut chunk decompressed partly");
            Ok(())
        }
        Err(e) => Err(format!("{} decompression failed: {e}", head.compression)),
    }
}

/// A record that carries something the readers use.
#[derive(Debug)]
pub(crate) enum Item {
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    Channel(ChannelRecord),
    Message {
        channel_id: u16,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
}

/// Parses a schema, channel or message record body.
fn parse_item(opcode: u8, body: &[u8]) -> Result<Item, String> {
    if opcode == op::MESSAGE {
        let header_ok = body.len() >= MESSAGE_HEADER_BYTES;
        return match (
            header_ok,
            le_u16(body, 0),
            le_u64(body, 6),
            le_u64(body, 14),
        ) {
            (true, Some(channel_id), Some(log_time), Some(publish_time)) => Ok(Item::Message {
                channel_id,
                log_time,
                publish_time,
                data: body[MESSAGE_HEADER_BYTES..].to_vec(),
            }),
            _ => Err(format!("message record of {} bytes", body.len())),
        };
    }
    match opcode {
        op::SCHEMA => SchemaRecord::parse(body).map(|s| Item::Schema {
            id: s.id,
            name: s.name,
            encoding: s.encoding,
            data: s.data,
        }),
        op::CHANNEL => ChannelRecord::parse(body).map(Item::Channel),
        _ => Err(format!(
            "record opcode {opcode:#04x} is not a schema, channel or message"
        )),
    }
}

/// Parses the records of a chunk into `items`. `cut`: the records end early (a cut file), so an
/// incomplete last record ends the list quietly. On a malformed record returns its offset in
/// `records` and what was wrong; `items` then holds the records before it.
fn parse_chunk_records(
    records: &[u8],
    cut: bool,
    items: &mut Vec<Item>,
) -> Result<(), (u64, String)> {
    let mut at = 0usize;
    while at < records.len() {
        let rest = &records[at..];
        let (Some(&opcode), Some(len)) = (rest.first(), le_u64(rest, 1)) else {
            return if cut {
                Ok(())
            } else {
                Err((
                    at as u64,
                    format!("{} bytes left, not a record", rest.len()),
                ))
            };
        };
        let available = (rest.len() - 9) as u64;
        if len > available {
            return if cut {
                Ok(())
            } else {
                Err((
                    at as u64,
                    format!(
                        "record (opcode {opcode:#04x}) of {len} bytes, {available} left in the chunk"
                    ),
                ))
            };
        }
        let body = &rest[9..9 + usize_of(len)];
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                items.push(parse_item(opcode, body).map_err(|r| (at as u64, r))?);
            }
            o if o >= 0x80 => {}
            o => return Err((at as u64, format!("opcode {o:#04x} inside a chunk"))),
        }
        at += 9 + usize_of(len);
    }
    Ok(())
}

/// Reads `[from, to)` through a CRC.
fn crc_of_range(file: &mut McapFile, from: u64, to: u64) -> BagResult<u32> {
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = Vec::new();
    let mut at = from;
    while at < to {
        let n = (to - at).min(RESYNC_WINDOW_BYTES);
        file.read_vec_at(at, n, &mut buf)?;
        hasher.update(&buf);
        at += n;
    }
    Ok(hasher.finalize())
}

/// What the summary of a file can do.
pub(crate) enum SummaryState {
    /// Intact and indexing every message: drives an indexed read.
    Usable(Box<SummaryIndex>),
    /// No summary, or one that does not index every message (an unchunked file): read linearly.
    Absent,
    /// Damaged: read linearly, and say so.
    Unusable { offset_bytes: u64, reason: String },
}

/// Loads and checks the summary section of a complete file.
pub(crate) fn load_summary(file: &mut McapFile) -> BagResult<SummaryState> {
    if !file.complete || file.len < 2 * MAGIC_BYTES + FOOTER_RECORD_BYTES {
        return Ok(SummaryState::Absent);
    }
    let footer_at = file.data_end - FOOTER_RECORD_BYTES;
    let mut footer = [0u8; FOOTER_RECORD_BYTES as usize];
    file.read_at(footer_at, &mut footer)?;
    let unusable = |offset_bytes, reason: String| {
        Ok(SummaryState::Unusable {
            offset_bytes,
            reason,
        })
    };
    if footer[0] != op::FOOTER || le_u64(&footer, 1) != Some(20) {
        return unusable(
            footer_at,
            "no footer record before the closing magic".into(),
        );
    }
    let summary_start = le_u64(&footer, 9).unwrap_or(0);
    let summary_crc = le_u32(&footer, 25).unwrap_or(0);
    if summary_start == 0 {
        return Ok(SummaryState::Absent);
    }
    if summary_start < MAGIC_BYTES || summary_start > footer_at {
        return unusable(
            footer_at,
            format!("footer names summary start {summary_start}, outside 8..={footer_at}"),
        );
    }
    // The CRC covers the summary and the footer up to (not including) the CRC field.
    let crc_end = footer_at + RECORD_PREFIX_BYTES + 16;
    if summary_crc != 0 {
        let computed = crc_of_range(file, summary_start, crc_end)?;
        if computed != summary_crc {
            return unusable(
                summary_start,
                format!(
                    "summary CRC mismatch: stored {summary_crc:#010x}, computed {computed:#010x}"
                ),
            );
        }
    }
    let summary = match parse_summary(file, summary_start, footer_at)? {
        Ok(Some(s)) => s,
        Ok(None) => return Ok(SummaryState::Absent),
        Err(reason) => return unusable(summary_start, reason),
    };
    if !summary_indexes_all_messages(&summary) {
        return Ok(SummaryState::Absent);
    }
    match check_chunk_indexes(file, &summary, summary_start)? {
        Ok(()) => Ok(SummaryState::Usable(Box::new(summary))),
        // The range recorded is the summary's; the reason names the chunk.
        Err((_, reason)) => unusable(summary_start, reason),
    }
}

/// Parses the summary section `[summary_start, footer_at)` record by record (every record and
/// field bounded by the section). `Ok(None)` for a section without schemas, channels or indexes.
fn parse_summary(
    file: &mut McapFile,
    summary_start: u64,
    footer_at: u64,
) -> BagResult<Result<Option<SummaryIndex>, String>> {
    let mut section = Vec::new();
    file.read_vec_at(summary_start, footer_at - summary_start, &mut section)?;
    let mut summary = SummaryIndex::default();
    let mut at = 0usize;
    let mut any = false;
    while at < section.len() {
        let (Some(&opcode), Some(len)) = (section.get(at), le_u64(&section, at + 1)) else {
            return Ok(Err(format!(
                "summary record at byte {} cut short",
                summary_start + at as u64
            )));
        };
        let body_start = at + 9;
        let Some(body) = usize::try_from(len)
            .ok()
            .and_then(|n| body_start.checked_add(n))
            .and_then(|end| section.get(body_start..end))
        else {
            return Ok(Err(format!(
                "summary record (opcode {opcode:#04x}) at byte {} declares {len} bytes, past the footer",
                summary_start + at as u64
            )));
        };
        let parsed = match opcode {
            op::SCHEMA => SchemaRecord::parse(body).map(|r| {
                summary.schemas.entry(r.id).or_insert(r);
            }),
            op::CHANNEL => ChannelRecord::parse(body).map(|r| {
                summary.channels.entry(r.id).or_insert(r);
            }),
            op::CHUNK_INDEX => ChunkIndex::parse(body).map(|r| summary.chunk_indexes.push(r)),
            op::STATISTICS => Statistics::parse(body).map(|r| summary.stats = Some(r)),
            _ => Ok(()),
        };
        if let Err(reason) = parsed {
            return Ok(Err(format!(
                "summary record at byte {}: {reason}",
                summary_start + at as u64
            )));
        }
        any |= matches!(
            opcode,
            op::SCHEMA | op::CHANNEL | op::CHUNK_INDEX | op::STATISTICS
        );
        at = body_start + body.len();
    }
    if let Some(missing) = summary
        .channels
        .values()
        .find(|c| c.schema_id != 0 && !summary.schemas.contains_key(&c.schema_id))
    {
        return Ok(Err(format!(
            "summary channel {} names schema {}, which the summary lacks",
            missing.id, missing.schema_id
        )));
    }
    Ok(Ok(any.then_some(summary)))
}

/// Whether the summary can drive an indexed read: it must index chunks and account for every message
/// (an unchunked file has messages outside any chunk index).
fn summary_indexes_all_messages(summary: &SummaryIndex) -> bool {
    let indexed: u64 = summary
        .chunk_indexes
        .iter()
        .map(|c| c.message_index_offsets.len() as u64)
        .sum();
    let total = summary.stats.as_ref().map_or(0, |s| s.message_count);
    !summary.chunk_indexes.is_empty() && (indexed > 0 || total == 0)
}

/// Reads the chunk header of the record at `at` (whose body has `available` bytes at most).
fn read_chunk_head(
    file: &mut McapFile,
    at: u64,
    available: u64,
) -> BagResult<Result<ChunkHead, String>> {
    let n = available.min(CHUNK_FIXED_BYTES + MAX_COMPRESSION_NAME_BYTES);
    let mut buf = Vec::new();
    file.read_vec_at(at + RECORD_PREFIX_BYTES, n, &mut buf)?;
    Ok(ChunkHead::parse(&buf))
}

/// Checks every chunk index entry against the chunk it points at, and the statistics against the
/// index: a damaged index must not steer reading (a flipped bit in an offset or time would skip
/// chunks or read garbage). On a mismatch returns where and what.
fn check_chunk_indexes(
    file: &mut McapFile,
    summary: &SummaryIndex,
    summary_start: u64,
) -> BagResult<Result<(), (u64, String)>> {
    let mut sorted: Vec<&ChunkIndex> = summary.chunk_indexes.iter().collect();
    sorted.sort_by_key(|c| c.chunk_start_offset);
    let mut prev_end = MAGIC_BYTES;
    for c in sorted {
        let at = c.chunk_start_offset;
        let bad = |reason: String| {
            Ok(Err((
                at,
                format!("chunk index entry for the chunk at byte {at}: {reason}"),
            )))
        };
        if at < prev_end {
            return bad(format!(
                "overlaps the previous chunk or message index (ends at byte {prev_end})"
            ));
        }
        let Some(end) = at.checked_add(c.chunk_length).filter(|&e| {
            e <= summary_start && c.chunk_length >= RECORD_PREFIX_BYTES + CHUNK_FIXED_BYTES
        }) else {
            return bad(format!(
                "length {} does not fit before the summary at byte {summary_start}",
                c.chunk_length
            ));
        };
        let mut prefix = [0u8; RECORD_PREFIX_BYTES as usize];
        file.read_at(at, &mut prefix)?;
        let record_len = le_u64(&prefix, 1).unwrap_or(0);
        if prefix[0] != op::CHUNK
            || Some(c.chunk_length) != record_len.checked_add(RECORD_PREFIX_BYTES)
        {
            return bad(format!(
                "points at a record with opcode {:#04x} and length {record_len}, not a chunk of {} bytes",
                prefix[0], c.chunk_length
            ));
        }
        let head = match read_chunk_head(file, at, record_len)? {
            Ok(h) => h,
            Err(reason) => return bad(reason),
        };
        if let Err(reason) = head.check_sizes(record_len) {
            return bad(reason);
        }
        let agrees = head.message_start_time == c.message_start_time
            && head.message_end_time == c.message_end_time
            && head.uncompressed_size == c.uncompressed_size
            && head.compressed_size == c.compressed_size
            && head.compression == c.compression;
        if !agrees {
            return bad(format!(
                "disagrees with the chunk header (index: times {}..{}, sizes {}/{}, {:?}; chunk: times {}..{}, sizes {}/{}, {:?})",
                c.message_start_time,
                c.message_end_time,
                c.compressed_size,
                c.uncompressed_size,
                c.compression,
                head.message_start_time,
                head.message_end_time,
                head.compressed_size,
                head.uncompressed_size,
                head.compression
            ));
        }
        let Some(indexes_end) = end
            .checked_add(c.message_index_length)
            .filter(|&e| e <= summary_start)
        else {
            return bad(format!(
                "message index length {} runs past the summary",
                c.message_index_length
            ));
        };
        for (&channel_id, &offset) in &c.message_index_offsets {
            if !summary.channels.contains_key(&channel_id) {
                return bad(format!("indexes unknown channel {channel_id}"));
            }
            if offset < end || offset.saturating_add(RECORD_PREFIX_BYTES + 2) > indexes_end {
                return bad(format!(
                    "message index of channel {channel_id} at byte {offset}, outside {end}..{indexes_end}"
                ));
            }
            let mut head = [0u8; RECORD_PREFIX_BYTES as usize + 2];
            file.read_at(offset, &mut head)?;
            if head[0] != op::MESSAGE_INDEX || le_u16(&head, 9) != Some(channel_id) {
                return bad(format!(
                    "no message index of channel {channel_id} at byte {offset}"
                ));
            }
        }
        prev_end = indexes_end.max(end);
    }
    if let Some(stats) = &summary.stats {
        let per_channel = stats
            .channel_message_counts
            .values()
            .try_fold(0u64, |acc, &n| acc.checked_add(n));
        if usize::try_from(stats.chunk_count).ok() != Some(summary.chunk_indexes.len()) {
            return Ok(Err((
                summary_start,
                format!(
                    "statistics count {} chunks, the summary indexes {}",
                    stats.chunk_count,
                    summary.chunk_indexes.len()
                ),
            )));
        }
        if per_channel != Some(stats.message_count) {
            return Ok(Err((
                summary_start,
                format!(
                    "statistics: {} messages, per-channel counts sum to {per_channel:?}",
                    stats.message_count
                ),
            )));
        }
    }
    Ok(Ok(()))
}

/// The summary to read `file` by, or `None` (read linearly); a damaged summary is recorded.
pub(crate) fn usable_summary(
    file: &mut McapFile,
    damage: &DamageLog,
) -> BagResult<Option<SummaryIndex>> {
    match load_summary(file)? {
        SummaryState::Usable(s) => Ok(Some(*s)),
        SummaryState::Absent => Ok(None),
        SummaryState::Unusable {
            offset_bytes,
            reason,
        } => {
            let length_bytes = file.data_end.saturating_sub(offset_bytes);
            damage.record(Damage {
                messages_lost: Some(0),
                reason: format!("{reason}; the file was read front to back instead"),
                ..file.damage(DamageKind::SummaryIgnored, offset_bytes, length_bytes)
            });
            Ok(None)
        }
    }
}

/// The topics of one MCAP file: from its summary, or by a linear scan where it has none (then the
/// counts are those of the readable records of a damaged file).
pub(crate) fn mcap_topics(path: &Path, damage: &DamageLog) -> BagResult<Vec<TopicInfo>> {
    let mut file = McapFile::open(path)?;
    let mut by_channel: BTreeMap<u16, TopicInfo> = BTreeMap::new();
    match usable_summary(&mut file, damage)? {
        Some(summary) if summary.stats.is_some() => {
            let counts = summary
                .stats
                .as_ref()
                .map(|s| s.channel_message_counts.clone())
                .unwrap_or_default();
            // Collected into the ordered map: the result does not depend on hash order.
            by_channel = summary
                .channels
                .iter()
                .map(|(id, ch)| {
                    let schema = summary.schemas.get(&ch.schema_id);
                    let count = counts.get(id).copied().unwrap_or(0);
                    (*id, channel_topic(ch, schema, count))
                })
                .collect();
        }
        _ => {
            let mut scan = LinearScan::new(file, damage.clone());
            let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
            let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
            while let Some(item) = scan.next_item() {
                match item {
                    Ok(Item::Schema {
                        id,
                        name,
                        encoding,
                        data,
                    }) => {
                        schemas.entry(id).or_insert((name, encoding, data));
                    }
                    Ok(Item::Channel(c)) => {
                        let (type_name, def) = match schemas.get(&c.schema_id) {
                            Some((name, enc, data)) => (name.clone(), Some(definition(enc, data))),
                            None => (String::new(), None),
                        };
                        by_channel.entry(c.id).or_insert_with(|| TopicInfo {
                            offered_qos_profiles: c
                                .metadata
                                .get("offered_qos_profiles")
                                .cloned()
                                .unwrap_or_default(),
                            type_description_hash: c.metadata.get("topic_type_hash").cloned(),
                            name: c.topic,
                            type_name,
                            serialization_format: c.message_encoding,
                            message_count: 0,
                            message_definition: def,
                        });
                    }
                    Ok(Item::Message { channel_id, .. }) => {
                        *counts.entry(channel_id).or_insert(0) += 1;
                    }
                    Err(e @ BagError::Truncated { .. }) => {
                        // Reported again, once, by `messages()`; the listing keeps what was
                        // readable so that callers can still choose topics.
                        tracing::debug!(error = %e, "topic listing stopped at the end of a cut file");
                        break;
                    }
                    Err(e) => return Err(e),
                }
            }
            for (id, t) in &mut by_channel {
                t.message_count = counts.get(id).copied().unwrap_or(0);
            }
        }
    }
    Ok(merge_by_topic(by_channel.into_values()))
}

/// Several channels may carry one topic (e.g. two publishers with different QoS): one entry each
/// topic, counts summed, in order of first channel id.
fn merge_by_topic(channels: impl Iterator<Item = TopicInfo>) -> Vec<TopicInfo> {
    let mut out: Vec<TopicInfo> = Vec::new();
    for t in channels {
        if let Some(existing) = out.iter_mut().find(|o| o.name == t.name) {
            existing.message_count += t.message_count;
        } else {
            out.push(t);
        }
    }
    out
}

fn definition(encoding: &str, data: &[u8]) -> MessageDefinition {
    MessageDefinition {
        encoding: encoding.to_owned(),
        text: String::from_utf8_lossy(data).into_owned(),
    }
}

fn channel_topic(
    ch: &ChannelRecord,
    schema: Option<&SchemaRecord>,
    message_count: u64,
) -> TopicInfo {
    TopicInfo {
        name: ch.topic.clone(),
        type_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
        serialization_format: ch.message_encoding.clone(),
        message_count,
        offered_qos_profiles: ch
            .metadata
            .get("offered_qos_profiles")
            .cloned()
            .unwrap_or_default(),
        type_description_hash: ch.metadata.get("topic_type_hash").cloned(),
        message_definition: schema.map(|s| definition(&s.encoding, &s.data)),
    }
}

fn to_ns(t: u64) -> i64 {
    i64::try_from(t).unwrap_or(i64::MAX)
}

/// Reads a file front to back, record by record, past any damage.
pub(crate) struct LinearScan {
    file: McapFile,
    damage: DamageLog,
    /// Offset of the next top-level record.
    pos: u64,
    /// Offset of the top-level record the queued items come from.
    origin: u64,
    /// Records of the current chunk not yet handed out.
    queue: VecDeque<Item>,
    /// A chunk record was seen: after damage, look for chunk-level records only (a message record
    /// found inside a damaged chunk must not come out unchecked).
    chunked: bool,
    /// After DataEnd: the summary's records (repeats of the data section's) are not used.
    in_summary: bool,
    /// A skipped chunk whose message count is being taken from the message indexes after it.
    counting: Option<Damage>,
    /// The error that ends the scan once the queue is drained.
    end_error: Option<BagError>,
    finished: bool,
    body: Vec<u8>,
    decoded: Vec<u8>,
    items: Vec<Item>,
}

impl LinearScan {
    pub(crate) fn new(file: McapFile, damage: DamageLog) -> Self {
        Self {
            file,
            damage,
            pos: MAGIC_BYTES,
            origin: MAGIC_BYTES,
            queue: VecDeque::new(),
            chunked: false,
            in_summary: false,
            counting: None,
            end_error: None,
            finished: false,
            body: Vec::new(),
            decoded: Vec::new(),
            items: Vec::new(),
        }
    }

    /// The next schema, channel or message record, in file order; `None` at the end. An error
    /// ends the scan (a cut file, an I/O error).
    pub(crate) fn next_item(&mut self) -> Option<BagResult<Item>> {
        loop {
            if let Some(item) = self.queue.pop_front() {
                return Some(Ok(item));
            }
            if let Some(e) = self.end_error.take() {
                self.finished = true;
                return Some(Err(e));
            }
            if self.finished {
                return None;
            }
            if let Err(e) = self.step() {
                self.flush_counting();
                self.finished = true;
                return Some(Err(e));
            }
        }
    }

    fn finish(&mut self) {
        self.flush_counting();
        self.finished = true;
    }

    /// Records the pending skipped-chunk damage with the count the message indexes gave.
    fn flush_counting(&mut self) {
        if let Some(d) = self.counting.take() {
            self.damage.record(d);
        }
    }

    /// The file was cut inside (or right after) the record at `at`.
    fn cut(&mut self, at: u64, reason: String) {
        self.flush_counting();
        let length_bytes = self.file.len - at;
        self.damage.record(Damage {
            reason,
            ..self.file.damage(DamageKind::Truncated, at, length_bytes)
        });
        self.end_error = Some(BagError::Truncated {
            path: self.file.path.clone(),
            offset_bytes: self.file.len,
        });
    }

    /// Handles the top-level record at `self.pos` and moves past it.
    fn step(&mut self) -> BagResult<()> {
        let pos = self.pos;
        self.origin = pos;
        let data_end = self.file.data_end;
        let remaining = data_end - pos;
        if remaining == 0 {
            if self.file.complete {
                self.finish();
            } else {
                self.cut(pos, format!("the file ends at byte {pos} without a footer"));
            }
            return Ok(());
        }
        if remaining < RECORD_PREFIX_BYTES {
            if self.file.complete {
                self.skip_to(
                    data_end,
                    pos,
                    format!("{remaining} bytes before the closing magic are not a record"),
                );
            } else {
                self.cut(
                    pos,
                    format!(
                        "the file ends at byte {} inside a record header",
                        self.file.len
                    ),
                );
            }
            return Ok(());
        }
        let mut prefix = [0u8; RECORD_PREFIX_BYTES as usize];
        self.file.read_at(pos, &mut prefix)?;
        let mut opcode = prefix[0];
        let mut len = le_u64(&prefix, 1).unwrap_or(u64::MAX);
        let available = remaining - RECORD_PREFIX_BYTES;
        // A chunk whose opcode byte is damaged (in an unchunked file, top-level messages are the
        // norm: not worth an extra read each).
        let may_be_chunk =
            opcode != op::CHUNK && !self.in_summary && (self.chunked || opcode != op::MESSAGE);
        if may_be_chunk && self.looks_like_chunk(pos, len, available)? {
            self.damage.record(Damage {
                messages_lost: Some(0),
                reason: format!(
                    "record at byte {pos} has opcode {opcode:#04x} but holds a consistent chunk header \
                     and is followed by a record; read as a chunk (its CRC checks the records)"
                ),
                ..self.file.damage(DamageKind::RecordRepaired, pos, 0)
            });
            opcode = op::CHUNK;
        }
        if opcode == op::CHUNK {
            len = self.repair_chunk_length(pos, len, available)?;
        }
        if self.in_summary && self.file.complete && (len > available || !known_opcode(opcode)) {
            // Nothing after DataEnd carries messages, and a damaged summary was recorded (or is
            // beyond what a reader needs): stop here rather than report its bytes again.
            tracing::debug!(
                offset = pos,
                "damaged record in the summary section, scan ends"
            );
            self.finish();
            return Ok(());
        }
        if !known_opcode(opcode) {
            let next = self.find_next_record(pos + 1)?;
            self.skip_to(
                next,
                pos,
                format!("unknown opcode {opcode:#04x} at byte {pos}"),
            );
            return Ok(());
        }
        if len > available || len > RECORD_LENGTH_LIMIT_BYTES {
            let reason = format!(
                "record (opcode {opcode:#04x}) at byte {pos} declares {len} bytes, {available} remain"
            );
            if self.file.complete {
                let next = self.find_next_record(pos + 1)?;
                self.skip_to(next, pos, reason);
            } else {
                if opcode == op::CHUNK {
                    self.read_cut_chunk(pos, available)?;
                }
                self.cut(
                    pos,
                    format!("{reason}: the file was cut at byte {}", self.file.len),
                );
            }
            return Ok(());
        }
        let next = pos + RECORD_PREFIX_BYTES + len;
        if opcode != op::MESSAGE_INDEX {
            self.flush_counting();
        }
        if matches!(opcode, op::CHUNK | op::MESSAGE) {
            // Data after a DataEnd: that DataEnd was a damaged opcode, not the end of the data.
            self.in_summary = false;
        }
        match opcode {
            op::FOOTER if next == data_end && self.file.complete => {
                self.finish();
                return Ok(());
            }
            op::FOOTER
                if !self.file.complete && next.saturating_add(MAGIC_BYTES) > self.file.len =>
            {
                self.cut(next, "the closing magic after the footer is cut".into());
                return Ok(());
            }
            op::FOOTER => {
                self.skip_to(
                    next,
                    pos,
                    format!("footer record at byte {pos}, not at the end of the file"),
                );
                return Ok(());
            }
            // A DataEnd record body is its 4-byte CRC; anything else is a damaged opcode.
            op::DATA_END if len == 4 => self.in_summary = true,
            op::DATA_END => {
                self.skip_to(
                    next,
                    pos,
                    format!("DataEnd record at byte {pos} of {len} bytes (4 expected)"),
                );
                return Ok(());
            }
            _ if self.in_summary => {}
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                let mut body = std::mem::take(&mut self.body);
                self.file
                    .read_vec_at(pos + RECORD_PREFIX_BYTES, len, &mut body)?;
                match parse_item(opcode, &body) {
                    Ok(item) => self.queue.push_back(item),
                    Err(reason) => self.damage.record(Damage {
                        messages_lost: (opcode == op::MESSAGE).then_some(1),
                        reason,
                        ..self
                            .file
                            .damage(DamageKind::BytesSkipped, pos, len + RECORD_PREFIX_BYTES)
                    }),
                }
                self.body = body;
            }
            op::CHUNK => {
                self.chunked = true;
                self.read_chunk(pos, len)?;
            }
            op::MESSAGE_INDEX => {
                if let Some(d) = &mut self.counting {
                    let mut head = [0u8; 6];
                    if len >= 6 {
                        self.file.read_at(pos + RECORD_PREFIX_BYTES, &mut head)?;
                        let entries = u64::from(le_u32(&head, 2).unwrap_or(0)) / 16;
                        d.messages_lost =
                            Some(d.messages_lost.unwrap_or(0).saturating_add(entries));
                    }
                }
            }
            _ => {}
        }
        self.pos = next;
        Ok(())
    }

    /// A chunk's record length must agree with its header. Where they disagree, the one that the
    /// next record confirms wins (a flipped bit in the length is then repaired and recorded).
    fn repair_chunk_length(&mut self, pos: u64, len: u64, available: u64) -> BagResult<u64> {
        let Ok(head) = read_chunk_head(&mut self.file, pos, available)? else {
            return Ok(len);
        };
        let Some(implied) = head.record_len().filter(|&n| n != len && n <= available) else {
            return Ok(len);
        };
        let declared_fits =
            len <= available && self.plausible_next(pos + RECORD_PREFIX_BYTES + len)?;
        if declared_fits || !self.plausible_next(pos + RECORD_PREFIX_BYTES + implied)? {
            return Ok(len);
        }
        self.damage.record(Damage {
            messages_lost: Some(0),
            reason: format!(
                "chunk at byte {pos}: record length {len} disagrees with its header ({} header bytes + compressed size {}); \
                 the header's length is confirmed by the record at byte {} and was used",
                head.head_len,
                head.compressed_size,
                pos + RECORD_PREFIX_BYTES + implied
            ),
            ..self.file.damage(DamageKind::RecordRepaired, pos, 0)
        });
        Ok(implied)
    }

    /// Whether the record at `pos` (body of `len` bytes) holds a chunk header consistent with its
    /// length and is followed by a plausible record: a chunk whose opcode byte is damaged.
    fn looks_like_chunk(&mut self, pos: u64, len: u64, available: u64) -> BagResult<bool> {
        if len > available || len < CHUNK_FIXED_BYTES {
            return Ok(false);
        }
        let consistent =
            read_chunk_head(&mut self.file, pos, len)?.is_ok_and(|h| h.check_sizes(len).is_ok());
        Ok(consistent && self.plausible_next(pos + RECORD_PREFIX_BYTES + len)?)
    }

    /// Reads, checks and parses the complete chunk record at `pos` (body of `len` bytes); a bad
    /// chunk is skipped whole and recorded.
    fn read_chunk(&mut self, pos: u64, len: u64) -> BagResult<()> {
        let mut body = std::mem::take(&mut self.body);
        self.file
            .read_vec_at(pos + RECORD_PREFIX_BYTES, len, &mut body)?;
        let mut items = std::mem::take(&mut self.items);
        items.clear();
        let result = ChunkHead::parse(&body).and_then(|head| {
            head.check_sizes(len)?;
            let stored = &body[usize_of(head.head_len)..];
            let in_decoded = decode_chunk(&head, stored, &mut self.decoded)?;
            let records = if in_decoded {
                &self.decoded[..]
            } else {
                stored
            };
            parse_chunk_records(records, false, &mut items).map_err(|(at, reason)| {
                format!("record at offset {at} of the chunk's records: {reason}")
            })
        });
        match result {
            Ok(()) => self.queue.extend(items.drain(..)),
            Err(reason) => {
                self.counting = Some(Damage {
                    reason,
                    ..self
                        .file
                        .damage(DamageKind::ChunkSkipped, pos, len + RECORD_PREFIX_BYTES)
                });
            }
        }
        self.items = items;
        self.body = body;
        Ok(())
    }

    /// The file was cut inside the chunk at `pos`: hands out the complete records of what is
    /// there (unverifiable: the CRC covers the whole chunk).
    fn read_cut_chunk(&mut self, pos: u64, available: u64) -> BagResult<()> {
        let mut body = std::mem::take(&mut self.body);
        self.file
            .read_vec_at(pos + RECORD_PREFIX_BYTES, available, &mut body)?;
        if let Ok(head) = ChunkHead::parse(&body)
            && head.uncompressed_size <= RECORD_LENGTH_LIMIT_BYTES
        {
            let stored = body.get(usize_of(head.head_len)..).unwrap_or_default();
            let mut items = Vec::new();
            let records = if head.compression.is_empty() {
                Some(stored)
            } else {
                decompress(&head, stored, &mut self.decoded, true)
                    .ok()
                    .map(|()| &self.decoded[..])
            };
            if let Some(records) = records
                && let Err((at, reason)) = parse_chunk_records(records, true, &mut items)
            {
                tracing::debug!(offset = at, %reason, "cut chunk has a malformed record");
            }
            self.queue.extend(items);
        }
        self.body = body;
        Ok(())
    }

    /// Skips the damaged bytes `[at, next)` and records them.
    fn skip_to(&mut self, next: u64, at: u64, reason: String) {
        self.flush_counting();
        self.damage.record(Damage {
            reason: format!("{reason}; skipped to byte {next}"),
            ..self.file.damage(DamageKind::BytesSkipped, at, next - at)
        });
        self.pos = next;
    }

    /// Whether a record can start at `at`: the end of the records, or a known opcode whose length
    /// fits (in a cut file the next record may be cut).
    fn plausible_next(&mut self, at: u64) -> BagResult<bool> {
        let end = self.file.data_end;
        if at == end {
            return Ok(true);
        }
        if at > end || end - at < RECORD_PREFIX_BYTES {
            return Ok(!self.file.complete && at <= end);
        }
        let mut prefix = [0u8; RECORD_PREFIX_BYTES as usize];
        self.file.read_at(at, &mut prefix)?;
        let len = le_u64(&prefix, 1).unwrap_or(u64::MAX);
        Ok(known_opcode(prefix[0])
            && (!self.file.complete || len <= end - at - RECORD_PREFIX_BYTES))
    }

    /// Whether a record resynchronisation may land on this opcode.
    fn resync_opcode(&self, opcode: u8) -> bool {
        match opcode {
            op::CHUNK | op::MESSAGE_INDEX | op::DATA_END | op::FOOTER => true,
            op::SCHEMA | op::CHANNEL | op::MESSAGE | op::ATTACHMENT | op::METADATA => !self.chunked,
            _ => false,
        }
    }

    /// Whether the record at `at` (opcode and length already read) looks real: its own fields are
    /// consistent and the record after it is plausible.
    fn plausible_record(&mut self, at: u64, opcode: u8, len: u64) -> BagResult<bool> {
        let end = self.file.data_end;
        if len > end - at - RECORD_PREFIX_BYTES {
            return Ok(false);
        }
        let own_fields_ok = match opcode {
            op::CHUNK => {
                read_chunk_head(&mut self.file, at, len)?.is_ok_and(|h| h.check_sizes(len).is_ok())
            }
            op::MESSAGE_INDEX => {
                let mut head = [0u8; 6];
                len >= 6 && {
                    self.file.read_at(at + RECORD_PREFIX_BYTES, &mut head)?;
                    let byte_len = u64::from(le_u32(&head, 2).unwrap_or(u32::MAX));
                    byte_len == len - 6 && byte_len % 16 == 0
                }
            }
            op::DATA_END => len == 4,
            op::FOOTER => return Ok(len == 20 && at + FOOTER_RECORD_BYTES == end),
            op::MESSAGE => len >= MESSAGE_HEADER_BYTES as u64,
            _ => len >= 4,
        };
        Ok(own_fields_ok && self.plausible_next(at + RECORD_PREFIX_BYTES + len)?)
    }

    /// The offset of the first plausible record at or after `from` (the end of the records if
    /// there is none).
    fn find_next_record(&mut self, from: u64) -> BagResult<u64> {
        let end = self.file.data_end;
        let mut window = Vec::new();
        let mut base = from;
        while base < end {
            let n = (end - base).min(RESYNC_WINDOW_BYTES);
            self.file.read_vec_at(base, n, &mut window)?;
            for i in 0..window.len() {
                let opcode = window[i];
                let at = base + i as u64;
                if !self.resync_opcode(opcode) || end - at < RECORD_PREFIX_BYTES {
                    continue;
                }
                let len = match le_u64(&window, i + 1) {
                    Some(len) => len,
                    None => {
                        let mut prefix = [0u8; RECORD_PREFIX_BYTES as usize];
                        self.file.read_at(at, &mut prefix)?;
                        le_u64(&prefix, 1).unwrap_or(u64::MAX)
                    }
                };
                if self.plausible_record(at, opcode, len)? {
                    return Ok(at);
                }
            }
            base += n;
        }
        Ok(end)
    }
}

struct ChannelEntry {
    topic: String,
    type_name: String,
    wanted: bool,
}

/// Messages of one MCAP file read front to back (no summary needed), past damage.
pub(crate) struct LinearMessages {
    scan: LinearScan,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelEntry>,
    filter: ReadFilter,
}

impl LinearMessages {
    pub(crate) fn new(file: McapFile, filter: ReadFilter, damage: DamageLog) -> Self {
        Self {
            scan: LinearScan::new(file, damage),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            filter,
        }
    }
}

impl Iterator for LinearMessages {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let item = match self.scan.next_item()? {
                Ok(item) => item,
                Err(e) => return Some(Err(e)),
            };
            match item {
                Item::Schema { id, name, .. } => {
                    self.schemas.entry(id).or_insert(name);
                }
                Item::Channel(c) => {
                    let type_name = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                    let wanted = self.filter.accepts_topic(&c.topic);
                    self.channels.entry(c.id).or_insert(ChannelEntry {
                        topic: c.topic,
                        type_name,
                        wanted,
                    });
                }
                Item::Message {
                    channel_id,
                    log_time,
                    publish_time,
                    data,
                } => {
                    let Some(ch) = self.channels.get(&channel_id) else {
                        let at = self.scan.origin;
                        self.scan.damage.record(Damage {
                            messages_lost: Some(1),
                            reason: format!(
                                "message (log time {log_time} ns) on channel {channel_id}, which no record declares"
                            ),
                            ..self.scan.file.damage(DamageKind::MessageSkipped, at, 0)
                        });
                        continue;
                    };
                    let log_time_ns = to_ns(log_time);
                    if !ch.wanted || !self.filter.accepts_time(log_time_ns) {
                        continue;
                    }
                    return Some(Ok(BagMessage {
                        topic: ch.topic.clone(),
                        type_name: ch.type_name.clone(),
                        log_time_ns,
                        publish_time_ns: Some(to_ns(publish_time)),
                        data,
                    }));
                }
            }
        }
    }
}

/// Messages of one MCAP file in log-time order, through its (checked) summary's chunk indexes.
pub(crate) struct IndexedMessages {
    file: McapFile,
    damage: DamageLog,
    channels: BTreeMap<u16, (String, String)>,
    filter: ReadFilter,
    /// The chunks to read, in (message start time, offset) order.
    chunks: Vec<ChunkIndex>,
    next_chunk: usize,
    /// Loaded chunks' wanted messages, each in log-time order, keyed by chunk offset.
    loaded: Vec<(u64, VecDeque<(u64, BagMessage)>)>,
    body: Vec<u8>,
    decoded: Vec<u8>,
}

impl IndexedMessages {
    pub(crate) fn new(
        file: McapFile,
        summary: &SummaryIndex,
        filter: ReadFilter,
        damage: DamageLog,
    ) -> Self {
        let channels: BTreeMap<u16, (String, String)> = summary
            .channels
            .iter()
            .map(|(id, ch)| (*id, (ch.topic.clone(), summary.type_name(ch))))
            .collect();
        let wanted: Vec<u16> = channels
            .iter()
            .filter(|(_, (topic, _))| filter.accepts_topic(topic))
            .map(|(id, _)| *id)
            .collect();
        let start = filter.start_ns.map(|s| u64::try_from(s).unwrap_or(0));
        let end = filter.end_ns.map(|e| u64::try_from(e).unwrap_or(0));
        let mut chunks: Vec<ChunkIndex> = summary
            .chunk_indexes
            .iter()
            .filter(|c| start.is_none_or(|s| c.message_end_time >= s))
            .filter(|c| end.is_none_or(|e| c.message_start_time < e))
            .filter(|c| {
                c.message_index_offsets.is_empty()
                    || c.message_index_offsets.keys().any(|id| wanted.contains(id))
            })
            .cloned()
            .collect();
        chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        Self {
            file,
            damage,
            channels,
            filter,
            chunks,
            next_chunk: 0,
            loaded: Vec::new(),
            body: Vec::new(),
            decoded: Vec::new(),
        }
    }

    /// Reads, checks and parses one indexed chunk into `loaded`; a bad chunk is skipped and
    /// recorded with the message count of its message indexes.
    fn load_chunk(&mut self, c: &ChunkIndex) -> BagResult<()> {
        let at = c.chunk_start_offset;
        let mut body = std::mem::take(&mut self.body);
        let body_len = c.chunk_length - RECORD_PREFIX_BYTES;
        self.file
            .read_vec_at(at + RECORD_PREFIX_BYTES, body_len, &mut body)?;
        let mut items = Vec::new();
        let result = ChunkHead::parse(&body).and_then(|head| {
            head.check_sizes(body_len)?;
            let stored = &body[usize_of(head.head_len)..];
            let in_decoded = decode_chunk(&head, stored, &mut self.decoded)?;
            let records = if in_decoded {
                &self.decoded[..]
            } else {
                stored
            };
            parse_chunk_records(records, false, &mut items).map_err(|(off, reason)| {
                format!("record at offset {off} of the chunk's records: {reason}")
            })
        });
        self.body = body;
        if let Err(reason) = result {
            let messages_lost = self.count_indexed_messages(c)?;
            self.damage.record(Damage {
                messages_lost,
                reason,
                ..self
                    .file
                    .damage(DamageKind::ChunkSkipped, at, c.chunk_length)
            });
            return Ok(());
        }
        let mut messages: Vec<(u64, BagMessage)> = Vec::new();
        for item in items {
            let Item::Message {
                channel_id,
                log_time,
                publish_time,
                data,
            } = item
            else {
                continue;
            };
            let Some((topic, type_name)) = self.channels.get(&channel_id) else {
                self.damage.record(Damage {
                    messages_lost: Some(1),
                    reason: format!(
                        "message (log time {log_time} ns) in the chunk at byte {at} on channel {channel_id}, which the summary does not declare"
                    ),
                    ..self.file.damage(DamageKind::MessageSkipped, at, 0)
                });
                continue;
            };
            let log_time_ns = to_ns(log_time);
            if !self.filter.accepts(topic, log_time_ns) {
                continue;
            }
            messages.push((
                log_time,
                BagMessage {
                    topic: topic.clone(),
                    type_name: type_name.clone(),
                    log_time_ns,
                    publish_time_ns: Some(to_ns(publish_time)),
                    data,
                },
            ));
        }
        // Stable: equal log times keep file order.
        messages.sort_by_key(|(t, _)| *t);
        if !messages.is_empty() {
            self.loaded.push((at, messages.into()));
        }
        Ok(())
    }

    /// The number of messages a chunk's message indexes list, if they are readable.
    fn count_indexed_messages(&mut self, c: &ChunkIndex) -> BagResult<Option<u64>> {
        let start = c.chunk_start_offset.saturating_add(c.chunk_length);
        if c.message_index_offsets.is_empty()
            || c.message_index_length > MESSAGE_INDEX_REGION_LIMIT_BYTES
        {
            return Ok(None);
        }
        let mut region = Vec::new();
        self.file
            .read_vec_at(start, c.message_index_length, &mut region)?;
        let mut total = 0u64;
        let mut at = 0usize;
        while at < region.len() {
            let (Some(&opcode), Some(len), Some(byte_len)) = (
                region.get(at),
                le_u64(&region, at + 1),
                le_u32(&region, at + 11),
            ) else {
                return Ok(None);
            };
            if opcode != op::MESSAGE_INDEX {
                return Ok(None);
            }
            total = total.saturating_add(u64::from(byte_len) / 16);
            at = at.saturating_add(9).saturating_add(usize_of(len));
        }
        Ok(Some(total))
    }
}

impl Iterator for IndexedMessages {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            // The earliest pending message, ties in file order.
            let best = self
                .loaded
                .iter()
                .enumerate()
                .filter_map(|(i, (offset, q))| q.front().map(|(t, _)| (*t, *offset, i)))
                .min();
            let load_first = match (best, self.chunks.get(self.next_chunk)) {
                (_, None) => false,
                (None, Some(_)) => true,
                (Some((t, offset, _)), Some(c)) => {
                    (c.message_start_time, c.chunk_start_offset) < (t, offset)
                }
            };
            if load_first {
                let c = self.chunks[self.next_chunk].clone();
                self.next_chunk += 1;
                if let Err(e) = self.load_chunk(&c) {
                    self.next_chunk = self.chunks.len();
                    self.loaded.clear();
                    return Some(Err(e));
                }
                continue;
            }
            let (_, _, i) = best?;
            let (_, queue) = &mut self.loaded[i];
            let message = queue.pop_front().map(|(_, m)| m);
            if queue.is_empty() {
                self.loaded.swap_remove(i);
            }
            if let Some(m) = message {
                return Some(Ok(m));
            }
        }
    }
}
