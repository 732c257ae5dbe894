//! Streaming reading of rosbag2 SQLite (.db3) storage files.
//!
//! Layouts read (checked against rosbag2 and the `rosbags` writer):
//! - schema 1/2 (Foxy/Galactic): `topics(id, name, type, serialization_format[, offered_qos_profiles])`,
//!   no `schema` table;
//! - schema 3 (Humble): a `schema(schema_version, ros_distro)` table, `topics` with
//!   `offered_qos_profiles`;
//! - schema 4 (Jazzy, and what `rosbags` writes): adds `topics.type_description_hash` and a
//!   `message_definitions(topic_type, encoding, encoded_message_definition, type_description_hash)` table.
//!
//! In every layout `messages(id INTEGER PRIMARY KEY, topic_id, timestamp, data)` with an index on
//! `timestamp`. Messages are read in `(timestamp, id)` order in keyset-paginated batches (each batch is
//! one short query that resumes after the last key), so memory is bounded by one batch and no
//! statement outlives a call. A damaged database yields every row SQLite could read before the error,
//! then the error.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};

use crate::damage::{Damage, DamageKind, DamageLog};
use crate::{BagError, BagMessage, BagResult, MessageDefinition, ReadFilter, TopicInfo};

/// The first 16 bytes of every SQLite 3 database.
pub(crate) const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// Rows per batch at most.
const BATCH_ROWS: usize = 1024;
/// Rows are read one id at a time after a damaged page only over an id range this wide at most
/// (rosbag2 numbers rows 1, 2, ...; a wider range is itself damage, and would take minutes).
const SALVAGE_ID_RANGE_LIMIT: i64 = 1 << 24;
/// A batch stops early once it holds this many payload bytes.
const BATCH_BYTES: usize = 8 * 1024 * 1024;

/// How much of a .db3 file is there, from its 100-byte header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Db3Extent {
    page_size: u64,
    file_len: u64,
    /// Whether the file is shorter than its header says (or ends inside a page).
    truncated: bool,
}

fn db3_extent(path: &Path) -> BagResult<Db3Extent> {
    let bytes_needed = 100;
    let mut file = std::fs::File::open(path).map_err(|e| BagError::io(path, e))?;
    let file_len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
    if file_len == 0 {
        return Err(BagError::EmptyFile {
            path: path.to_path_buf(),
            reason: "0 bytes".into(),
        });
    }
    let mut header = [0u8; 100];
    let head_len = usize::try_from(file_len.min(bytes_needed)).unwrap_or(0);
    std::io::Read::read_exact(&mut file, &mut header[..head_len])
        .map_err(|e| BagError::io(path, e))?;
    if !header[..head_len].starts_with(&SQLITE_MAGIC[..head_len.min(SQLITE_MAGIC.len())]) {
        return Err(BagError::NotARosbag2Db {
            path: path.to_path_buf(),
            reason: "not an SQLite 3 database (no `SQLite format 3` header)".into(),
        });
    }
    if file_len < bytes_needed {
        return Err(BagError::Truncated {
            path: path.to_path_buf(),
            offset_bytes: file_len,
        });
    }
    let be32 = |at: usize| {
        u32::from_be_bytes([header[at], header[at + 1], header[at + 2], header[at + 3]])
    };
    let page_size = match u16::from_be_bytes([header[16], header[17]]) {
        1 => 65_536,
        n => u64::from(n).max(512),
    };
    // The in-header page count is valid when "version-valid-for" equals the change counter.
    let header_pages = if be32(92) == be32(24) {
        u64::from(be32(28))
    } else {
        0
    };
    let truncated = file_len % page_size != 0 || file_len < header_pages * page_size;
    Ok(Db3Extent {
        page_size,
        file_len,
        truncated,
    })
}

/// A copy of the whole pages of a truncated database with the header's page count set to them:
/// SQLite then reports a reference to a missing page as corruption instead of reading zeros from
/// past the end of the file (which it would hand out as message bytes).
fn whole_page_copy(path: &Path, extent: Db3Extent) -> BagResult<tempfile::NamedTempFile> {
    let pages = extent.file_len / extent.page_size;
    let io = |e| BagError::io(path, e);
    let mut copy = tempfile::Builder::new()
        .prefix("rsu_bag_truncated_")
        .suffix(".db3")
        .tempfile()
        .map_err(io)?;
    let mut src = std::fs::File::open(path).map_err(io)?;
    std::io::copy(
        &mut std::io::Read::take(&mut src, pages * extent.page_size),
        copy.as_file_mut(),
    )
    .map_err(io)?;
    let file = copy.as_file_mut();
    let mut header = [0u8; 100];
    std::io::Seek::seek(file, std::io::SeekFrom::Start(0)).map_err(io)?;
    std::io::Read::read_exact(file, &mut header).map_err(io)?;
    let pages_be = u32::try_from(pages).unwrap_or(u32::MAX).to_be_bytes();
    header[28..32].copy_from_slice(&pages_be);
    let counter = [header[24], header[25], header[26], header[27]];
    header[92..96].copy_from_slice(&counter);
    std::io::Seek::seek(file, std::io::SeekFrom::Start(0)).map_err(io)?;
    std::io::Write::write_all(file, &header).map_err(io)?;
    Ok(copy)
}

/// An open .db3 file with its layout detected.
pub(crate) struct Db3 {
    /// The file as given (named in errors).
    path: PathBuf,
    conn: Connection,
    /// For a truncated file: where it ends; SQLite reads a whole-page copy (kept alive here).
    truncated_at: Option<u64>,
    _copy: Option<tempfile::NamedTempFile>,
    /// rosbag2 schema version (1..=4), detected as `rosbags` does.
    pub(crate) schema_version: i64,
    has_qos: bool,
    has_hash: bool,
    has_definitions: bool,
}

impl Db3 {
    pub(crate) fn open(path: &Path) -> BagResult<Self> {
        let extent = db3_extent(path)?;
        let (copy, truncated_at) = if extent.truncated {
            if extent.file_len < extent.page_size {
                return Err(BagError::Truncated {
                    path: path.to_path_buf(),
                    offset_bytes: extent.file_len,
                });
            }
            (Some(whole_page_copy(path, extent)?), Some(extent.file_len))
        } else {
            (None, None)
        };
        let sq = |e| match truncated_at {
            Some(offset_bytes) => {
                tracing::debug!(path = %path.display(), error = %e, "SQLite error in a truncated file");
                BagError::Truncated {
                    path: path.to_path_buf(),
                    offset_bytes,
                }
            }
            None => BagError::sqlite(path, e),
        };
        let read_path = copy.as_ref().map_or(path, |c| c.path());
        let conn = Connection::open_with_flags(
            read_path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sq)?;
        let tables: Vec<String> = {
            let mut stmt = conn
                .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
                .map_err(sq)?;
            stmt.query_map([], |r| r.get(0))
                .map_err(sq)?
                .collect::<Result<_, _>>()
                .map_err(sq)?
        };
        for needed in ["messages", "topics"] {
            if !tables.iter().any(|t| t == needed) {
                return Err(BagError::NotARosbag2Db {
                    path: path.to_path_buf(),
                    reason: format!("no `{needed}` table"),
                });
            }
        }
        let topic_columns: Vec<String> = {
            let mut stmt = conn.prepare("PRAGMA table_info(topics)").map_err(sq)?;
            stmt.query_map([], |r| r.get(1))
                .map_err(sq)?
                .collect::<Result<_, _>>()
                .map_err(sq)?
        };
        let has_qos = topic_columns.iter().any(|c| c == "offered_qos_profiles");
        let has_hash = topic_columns.iter().any(|c| c == "type_description_hash");
        let has_definitions = tables.iter().any(|t| t == "message_definitions");
        let schema_version = if tables.iter().any(|t| t == "schema") {
            conn.query_row("SELECT schema_version FROM schema", [], |r| r.get(0))
                .map_err(sq)?
        } else if has_qos {
            2
        } else {
            1
        };
        Ok(Self {
            path: path.to_path_buf(),
            conn,
            truncated_at,
            _copy: copy,
            schema_version,
            has_qos,
            has_hash,
            has_definitions,
        })
    }

    /// The error to report for an SQLite failure: a truncated file is reported as truncated.
    fn error(&self, e: rusqlite::Error) -> BagError {
        match self.truncated_at {
            Some(offset_bytes) => {
                tracing::debug!(path = %self.path.display(), error = %e, "SQLite error in a truncated file");
                BagError::Truncated {
                    path: self.path.clone(),
                    offset_bytes,
                }
            }
            None => BagError::sqlite(&self.path, e),
        }
    }

    /// Topic ids to (name, type).
    fn topic_names(&self) -> BagResult<BTreeMap<i64, (String, String)>> {
        let sq = |e| self.error(e);
        let mut stmt = self
            .conn
            .prepare("SELECT id, name, type FROM topics ORDER BY id")
            .map_err(sq)?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, (r.get(1)?, r.get(2)?))))
            .map_err(sq)?;
        rows.collect::<Result<_, _>>().map_err(sq)
    }

    /// The topics in id order; `with_counts` counts messages (a scan of the messages table).
    pub(crate) fn topics(&self, with_counts: bool) -> BagResult<Vec<TopicInfo>> {
        let sq = |e| self.error(e);
        let qos = if self.has_qos {
            "offered_qos_profiles"
        } else {
            "''"
        };
        let hash = if self.has_hash {
            "type_description_hash"
        } else {
            "NULL"
        };
        let sql = format!(
            "SELECT id, name, type, serialization_format, {qos}, {hash} FROM topics ORDER BY id"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(sq)?;
        let topics: Vec<(i64, TopicInfo)> = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    TopicInfo {
                        name: r.get(1)?,
                        type_name: r.get(2)?,
                        serialization_format: r.get(3)?,
                        message_count: 0,
                        offered_qos_profiles: r.get(4)?,
                        type_description_hash: r
                            .get::<_, Option<String>>(5)?
                            .filter(|h| !h.is_empty()),
                        message_definition: None,
                    },
                ))
            })
            .map_err(sq)?
            .collect::<Result<_, _>>()
            .map_err(sq)?;
        let counts: BTreeMap<i64, u64> = if with_counts && self.truncated_at.is_some() {
            // Count the readable prefix; the damage itself is reported by the message iterator.
            let mut counts = BTreeMap::new();
            let mut stmt = self
                .conn
                .prepare("SELECT topic_id FROM messages ORDER BY timestamp, id")
                .map_err(sq)?;
            if let Ok(mut rows) = stmt.query([]) {
                while let Ok(Some(row)) = rows.next() {
                    let Ok(id) = row.get::<_, i64>(0) else {
                        continue;
                    };
                    *counts.entry(id).or_insert(0) += 1;
                }
            }
            counts
        } else if with_counts {
            let mut stmt = self
                .conn
                .prepare(
                    "SELECT topic_id, COUNT(*) FROM messages WHERE typeof(topic_id) = 'integer' GROUP BY topic_id",
                )
                .map_err(sq)?;
            stmt.query_map([], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?.unsigned_abs()))
            })
            .map_err(sq)?
            .collect::<Result<_, _>>()
            .map_err(sq)?
        } else {
            BTreeMap::new()
        };
        let definitions: BTreeMap<String, MessageDefinition> = if self.has_definitions {
            let mut stmt = self
                .conn
                .prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions ORDER BY id")
                .map_err(sq)?;
            stmt.query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    MessageDefinition {
                        encoding: r.get(1)?,
                        text: r.get(2)?,
                    },
                ))
            })
            .map_err(sq)?
            .collect::<Result<_, _>>()
            .map_err(sq)?
        } else {
            BTreeMap::new()
        };
        Ok(topics
            .into_iter()
            .map(|(id, mut t)| {
                t.message_count = counts.get(&id).copied().unwrap_or(0);
                t.message_definition = definitions.get(&t.type_name).cloned();
                t
            })
            .collect())
    }
}

/// Messages of one .db3 file in `(timestamp, id)` order.
pub(crate) struct Db3Messages {
    db: Db3,
    sql: String,
    topics: BTreeMap<i64, (String, String)>,
    last_key: (i64, i64),
    batch: VecDeque<BagMessage>,
    pending_error: Option<BagError>,
    exhausted: bool,
    damage: DamageLog,
    /// Rows yielded or recorded as skipped so far, to check against SQLite's count at the end.
    accounted: std::cell::Cell<u64>,
    /// Whether the count check ran.
    count_checked: bool,
    /// The filter, for rows read one by one after corruption.
    filter: ReadFilter,
    /// Set once the ordered scan hit a damaged page: the remaining rows are read by id.
    salvage: Option<Salvage>,
}

/// Reading the rows after a damaged page one id at a time, each a separate descent of the table's
/// b-tree, so that only the rows on unreadable pages are lost.
struct Salvage {
    next_id: i64,
    max_id: i64,
    /// Rows up to this key were yielded by the ordered scan before the damage.
    done_key: (i64, i64),
    /// The ids that could not be read, as a range not yet recorded.
    bad: Option<(i64, i64)>,
    /// What SQLite said when the ordered scan failed.
    reason: String,
}

/// SQLite's name of a value's storage class.
fn type_name(v: rusqlite::types::ValueRef<'_>) -> &'static str {
    match v {
        rusqlite::types::ValueRef::Null => "NULL",
        rusqlite::types::ValueRef::Integer(_) => "an integer",
        rusqlite::types::ValueRef::Real(_) => "a real",
        rusqlite::types::ValueRef::Text(_) => "text",
        rusqlite::types::ValueRef::Blob(_) => "a blob",
    }
}

impl Db3Messages {
    pub(crate) fn open(path: &Path, filter: &ReadFilter, damage: DamageLog) -> BagResult<Self> {
        let db = Db3::open(path)?;
        let topics = db.topic_names()?;
        let mut sql = String::from(
            "SELECT id, topic_id, timestamp, data FROM messages WHERE (timestamp, id) > (?1, ?2)",
        );
        if let Some(start) = filter.start_ns {
            sql.push_str(&format!(" AND timestamp >= {start}"));
        }
        if let Some(end) = filter.end_ns {
            sql.push_str(&format!(" AND timestamp < {end}"));
        }
        if let Some(wanted) = &filter.topics {
            // Integer ids from the file itself: nothing user-typed reaches the SQL text.
            let ids: Vec<String> = topics
                .iter()
                .filter(|(_, (name, _))| wanted.contains(name))
                .map(|(id, _)| id.to_string())
                .collect();
            sql.push_str(&format!(" AND topic_id IN ({})", ids.join(",")));
        }
        sql.push_str(&format!(" ORDER BY timestamp, id LIMIT {BATCH_ROWS}"));
        Ok(Self {
            db,
            sql,
            topics,
            last_key: (i64::MIN, i64::MIN),
            batch: VecDeque::new(),
            pending_error: None,
            exhausted: false,
            damage,
            filter: filter.clone(),
            salvage: None,
            accounted: std::cell::Cell::new(0),
            count_checked: false,
        })
    }

    /// At the clean end of the rows: SQLite's count of the rows the filter selects, against the
    /// rows read. A damaged page can hide rows from a scan without an error (a damaged rowid or
    /// cell pointer); the difference is recorded.
    fn check_count(&mut self) {
        let mut sql = String::from("SELECT count(*) FROM messages WHERE 1");
        if let Some(start) = self.filter.start_ns {
            sql.push_str(&format!(" AND timestamp >= {start}"));
        }
        if let Some(end) = self.filter.end_ns {
            sql.push_str(&format!(" AND timestamp < {end}"));
        }
        if let Some(wanted) = &self.filter.topics {
            let ids: Vec<String> = self
                .topics
                .iter()
                .filter(|(_, (name, _))| wanted.contains(name))
                .map(|(id, _)| id.to_string())
                .collect();
            sql.push_str(&format!(" AND topic_id IN ({})", ids.join(",")));
        }
        let counted = self
            .db
            .conn
            .query_row(&sql, [], |r| r.get::<_, i64>(0))
            .map(i64::unsigned_abs);
        if let Ok(counted) = counted
            && counted > self.accounted.get()
        {
            self.row_damage(
                0,
                Some(counted - self.accounted.get()),
                format!(
                    "SQLite counts {counted} matching rows, {} were read or reported: the others are on damaged pages",
                    self.accounted.get()
                ),
            );
        }
    }

    fn row_damage(&self, row_id: i64, messages_lost: Option<u64>, reason: String) {
        let accounted = self.accounted.get();
        self.accounted
            .set(accounted.saturating_add(messages_lost.unwrap_or(0)));
        self.damage.record(Damage {
            path: self.db.path.clone(),
            kind: DamageKind::RowSkipped,
            offset_bytes: row_id.unsigned_abs(),
            length_bytes: 0,
            messages_lost,
            reason,
        });
    }

    /// Reads the next batch; rows read before an error are kept and the error is held back until
    /// they have been yielded.
    fn fill(&mut self) {
        let result = (|| -> rusqlite::Result<usize> {
            let mut stmt = self.db.conn.prepare_cached(&self.sql)?;
            let mut rows = stmt.query(rusqlite::params![self.last_key.0, self.last_key.1])?;
            let (mut n, mut bytes) = (0usize, 0usize);
            while let Some(row) = rows.next()? {
                // `id` is the INTEGER PRIMARY KEY (the rowid), always an integer.
                let id: i64 = row.get(0)?;
                let rusqlite::types::ValueRef::Integer(timestamp) = row.get_ref(2)? else {
                    // Rows sort by timestamp, integers first: every row from here on has a
                    // non-integer timestamp and no key to page by.
                    let remaining = self
                        .db
                        .conn
                        .query_row(
                            "SELECT COUNT(*) FROM messages WHERE typeof(timestamp) != 'integer'",
                            [],
                            |r| r.get::<_, i64>(0),
                        )
                        .ok()
                        .map(i64::unsigned_abs);
                    self.row_damage(
                        id,
                        remaining,
                        format!(
                            "row id {id} has {} as its timestamp; it and every later row with a non-integer timestamp were not read",
                            type_name(row.get_ref(2)?)
                        ),
                    );
                    return Ok(0);
                };
                self.last_key = (timestamp, id);
                n += 1;
                let topic_id = match row.get_ref(1)? {
                    rusqlite::types::ValueRef::Integer(t) => t,
                    other => {
                        self.row_damage(
                            id,
                            Some(1),
                            format!("row id {id} has {} as its topic id", type_name(other)),
                        );
                        continue;
                    }
                };
                let data: Vec<u8> = match row.get_ref(3)? {
                    rusqlite::types::ValueRef::Blob(b) | rusqlite::types::ValueRef::Text(b) => {
                        b.to_vec()
                    }
                    other => {
                        self.row_damage(
                            id,
                            Some(1),
                            format!(
                                "row id {id} (timestamp {timestamp}) has {} as its data, not a blob",
                                type_name(other)
                            ),
                        );
                        continue;
                    }
                };
                bytes += data.len();
                let (topic, type_name) = self.topics.get(&topic_id).cloned().unwrap_or_default();
                self.accounted.set(self.accounted.get() + 1);
                self.batch.push_back(BagMessage {
                    topic,
                    type_name,
                    log_time_ns: timestamp,
                    publish_time_ns: None,
                    data,
                });
                if bytes >= BATCH_BYTES {
                    return Ok(usize::MAX);
                }
            }
            Ok(n)
        })();
        match result {
            Ok(n) if n < BATCH_ROWS => self.exhausted = true,
            Ok(_) => {}
            Err(e) if self.db.truncated_at.is_none() && is_corruption(&e) => self.start_salvage(&e),
            Err(e) => {
                self.exhausted = true;
                self.pending_error = Some(self.db.error(e));
            }
        }
        // A truncated file always ends with its error, even where SQLite read every row it indexes.
        if self.exhausted && self.pending_error.is_none() && self.db.truncated_at.is_some() {
            self.pending_error = Some(self.db.error(rusqlite::Error::InvalidQuery));
        }
    }
}

/// Whether SQLite reports a damaged database (as opposed to a missing table or a busy file).
fn is_corruption(e: &rusqlite::Error) -> bool {
    matches!(
        e.sqlite_error_code(),
        Some(rusqlite::ErrorCode::DatabaseCorrupt | rusqlite::ErrorCode::NotADatabase)
    )
}

impl Db3Messages {
    /// The ordered scan hit a damaged page: read the remaining rows by id, when the id range is
    /// readable; else end with the error.
    fn start_salvage(&mut self, e: &rusqlite::Error) {
        let conn = &self.db.conn;
        let range = conn
            .query_row("SELECT min(id), max(id) FROM messages", [], |r| {
                Ok((r.get::<_, Option<i64>>(0)?, r.get::<_, Option<i64>>(1)?))
            })
            .or_else(|_| {
                // The b-tree's edges are damaged: rosbag2 numbers rows 1..=n.
                conn.query_row("SELECT count(*) FROM messages", [], |r| r.get::<_, i64>(0))
                    .map(|n| (Some(1), Some(n.saturating_mul(2).saturating_add(1024))))
            });
        match range {
            Ok((Some(min_id), Some(max_id)))
                if max_id.saturating_sub(min_id) <= SALVAGE_ID_RANGE_LIMIT =>
            {
                tracing::debug!(path = %self.db.path.display(), error = %e, "damaged page, reading the remaining rows by id");
                self.salvage = Some(Salvage {
                    next_id: min_id,
                    max_id,
                    done_key: self.last_key,
                    bad: None,
                    reason: e.to_string(),
                });
            }
            _ => {
                self.exhausted = true;
                self.pending_error = Some(BagError::sqlite(
                    &self.db.path,
                    rusqlite::Error::SqliteFailure(
                        rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_CORRUPT),
                        Some(e.to_string()),
                    ),
                ));
            }
        }
    }

    /// Records the pending range of unreadable ids.
    fn flush_bad(&mut self) {
        let Some(s) = &mut self.salvage else { return };
        let Some((first, last)) = s.bad.take() else {
            return;
        };
        let reason = format!(
            "row ids {first}..={last} are on damaged pages ({}); the rows after them were read by id",
            s.reason
        );
        self.row_damage(first, None, reason);
    }

    /// Reads up to a batch of rows by id after a damaged page.
    fn fill_salvage(&mut self) {
        let wanted_topics: Option<Vec<i64>> = self.filter.topics.as_ref().map(|wanted| {
            self.topics
                .iter()
                .filter(|(_, (name, _))| wanted.contains(name))
                .map(|(id, _)| *id)
                .collect()
        });
        for _ in 0..BATCH_ROWS {
            let Some(s) = &mut self.salvage else { return };
            if s.next_id > s.max_id {
                self.flush_bad();
                self.exhausted = true;
                return;
            }
            let id = s.next_id;
            s.next_id = s.next_id.saturating_add(1);
            if id == i64::MAX {
                s.max_id = i64::MIN;
            }
            let done_key = s.done_key;
            let row = self.db.conn.query_row(
                "SELECT topic_id, timestamp, data FROM messages WHERE id = ?1",
                [id],
                |r| {
                    Ok((
                        r.get_ref(0)?.as_i64().ok(),
                        r.get_ref(1)?.as_i64().ok(),
                        match r.get_ref(2)? {
                            rusqlite::types::ValueRef::Blob(b)
                            | rusqlite::types::ValueRef::Text(b) => Some(b.to_vec()),
                            _ => None,
                        },
                    ))
                },
            );
            let (topic_id, timestamp, data) = match row {
                Err(rusqlite::Error::QueryReturnedNoRows) => {
                    self.flush_bad();
                    continue;
                }
                Err(_) => {
                    if let Some(s) = &mut self.salvage {
                        s.bad = Some(s.bad.map_or((id, id), |(first, _)| (first, id)));
                    }
                    continue;
                }
                Ok(row) => row,
            };
            self.flush_bad();
            let (Some(topic_id), Some(timestamp), Some(data)) = (topic_id, timestamp, data) else {
                self.row_damage(id, Some(1), format!("row id {id} has a damaged column"));
                continue;
            };
            let wanted = (timestamp, id) > done_key
                && self.filter.accepts_time(timestamp)
                && wanted_topics.as_ref().is_none_or(|w| w.contains(&topic_id));
            if wanted {
                let (topic, type_name) = self.topics.get(&topic_id).cloned().unwrap_or_default();
                self.accounted.set(self.accounted.get() + 1);
                self.batch.push_back(BagMessage {
                    topic,
                    type_name,
                    log_time_ns: timestamp,
                    publish_time_ns: None,
                    data,
                });
            }
        }
    }
}

impl Iterator for Db3Messages {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.batch.is_empty() && !self.exhausted {
            if self.salvage.is_some() {
                self.fill_salvage();
            } else {
                self.fill();
            }
        }
        if self.exhausted
            && !self.count_checked
            && self.pending_error.is_none()
            && self.db.truncated_at.is_none()
        {
            self.count_checked = true;
            self.check_count();
        }
        if let Some(m) = self.batch.pop_front() {
            return Some(Ok(m));
        }
        self.pending_error.take().map(Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_rows_with_unknown_topic_id_still_yield_bytes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("t.db3");
        let conn = Connection::open(&path).expect("create");
        conn.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, serialization_format TEXT);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr');
             INSERT INTO messages VALUES (1, 1, 20, x'00010000'), (2, 1, 10, x'0001'), (3, 9, 15, x'00');",
        )
        .expect("schema");
        drop(conn);
        let db = Db3::open(&path).expect("open");
        assert_eq!(db.schema_version, 1);
        let msgs: Vec<_> = Db3Messages::open(&path, &ReadFilter::all(), DamageLog::default())
            .expect("open")
            .collect::<Result<_, _>>()
            .expect("read");
        let times: Vec<i64> = msgs.iter().map(|m| m.log_time_ns).collect();
        assert_eq!(times, [10, 15, 20]);
        assert_eq!(msgs[1].topic, "");
        assert_eq!(msgs[0].data, [0, 1]);
    }

    #[test]
    fn pagination_resumes_after_equal_timestamps() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("t.db3");
        let conn = Connection::open(&path).expect("create");
        conn.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, serialization_format TEXT);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);
             INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr');",
        )
        .expect("schema");
        let n = BATCH_ROWS * 2 + 7;
        let tx = conn.unchecked_transaction().expect("transaction");
        {
            let mut stmt = tx
                .prepare("INSERT INTO messages (topic_id, timestamp, data) VALUES (1, ?1, ?2)")
                .expect("prepare");
            for i in 0..n {
                // Many equal timestamps across batch boundaries.
                stmt.execute(rusqlite::params![
                    (i / 100) as i64,
                    (i as u32).to_le_bytes().to_vec()
                ])
                .expect("insert");
            }
        }
        tx.commit().expect("commit");
        drop(conn);
        let msgs: Vec<_> = Db3Messages::open(&path, &ReadFilter::all(), DamageLog::default())
            .expect("open")
            .collect::<Result<_, _>>()
            .expect("read");
        assert_eq!(msgs.len(), n);
        for (i, m) in msgs.iter().enumerate() {
            assert_eq!(m.data, (i as u32).to_le_bytes());
        }
    }
}
