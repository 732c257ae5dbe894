//! [`BagReader`]: one entry point for bag directories and single storage files.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::damage::{DamageLog, DamageReport};
use crate::mcap_read::{
    IndexedMessages, LinearMessages, MCAP_MAGIC, McapFile, mcap_topics, usable_summary,
};
use crate::sqlite_read::{Db3, Db3Messages, SQLITE_MAGIC};
use crate::{BagError, BagMessage, BagMetadata, BagResult, ReadFilter, StorageKind, TopicInfo};

/// A rosbag2 bag opened for reading.
///
/// Damage the reader can read past (a chunk with a bad CRC, a damaged summary, bytes that are not
/// a record, an unreadable SQLite row) does not end iteration: it is skipped and recorded, and
/// [`BagReader::damage`] (or [`Messages::damage`]) tells what was skipped once the messages have
/// been read. A file cut short ends with one [`BagError::Truncated`] item.
///
/// ```no_run
/// # fn main() -> Result<(), rsu_bag::BagError> {
/// let bag = rsu_bag::BagReader::open("recording/".as_ref())?;
/// for msg in bag.messages(&rsu_bag::ReadFilter::all()) {
///     let msg = msg?;
///     let _ = (msg.topic, msg.log_time_ns, msg.data);
/// }
/// for skipped in &bag.damage().items {
///     tracing::warn!("{skipped}");
/// }
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct BagReader {
    path: PathBuf,
    storage: StorageKind,
    files: Vec<PathBuf>,
    metadata: Option<BagMetadata>,
    topics: Vec<TopicInfo>,
    /// Damage found by `open` and by every message iterator of this reader (shared by clones).
    damage: DamageLog,
}

fn sniff(path: &Path) -> BagResult<StorageKind> {
    let mut head = [0u8; 16];
    let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
    if file.metadata().map_err(|e| BagError::io(path, e))?.len() == 0 {
        return Err(BagError::EmptyFile {
            path: path.to_path_buf(),
            reason: "0 bytes".into(),
        });
    }
    let mut filled = 0;
    while filled < head.len() {
        match file.read(&mut head[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(BagError::io(path, e)),
        }
    }
    if head[..filled].starts_with(MCAP_MAGIC) {
        return Ok(StorageKind::Mcap);
    }
    if head[..filled].starts_with(SQLITE_MAGIC) {
        return Ok(StorageKind::Sqlite3);
    }
    // Too damaged to sniff: trust the extension, so that the storage reader reports the damage.
    match path.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Ok(StorageKind::Mcap),
        Some("db3") => Ok(StorageKind::Sqlite3),
        _ => Err(BagError::UnknownStorage {
            path: path.to_path_buf(),
        }),
    }
}

fn file_topics(
    path: &Path,
    storage: StorageKind,
    with_counts: bool,
    damage: &DamageLog,
) -> BagResult<Vec<TopicInfo>> {
    match storage {
        StorageKind::Mcap => mcap_topics(path, damage),
        StorageKind::Sqlite3 => Db3::open(path)?.topics(with_counts),
    }
}

impl BagReader {
    /// Opens a bag directory (with `metadata.yaml`) or a single `.mcap` / `.db3` file, and lists its
    /// topics (from metadata.yaml, else from the file: the MCAP summary or the SQLite tables).
    pub fn open(path: &Path) -> BagResult<Self> {
        let damage = DamageLog::default();
        if path.is_dir() {
            let metadata = BagMetadata::read(path)?;
            let files = metadata.file_paths(path);
            let mut topics = metadata.topics.clone();
            // metadata.yaml carries no message definitions: take them from the first file.
            if let Some(first) = files.first() {
                let from_file = file_topics(first, metadata.storage, false, &damage)?;
                for t in &mut topics {
                    if let Some(f) = from_file.iter().find(|f| f.name == t.name) {
                        t.message_definition.clone_from(&f.message_definition);
                        if t.type_description_hash.is_none() {
                            t.type_description_hash.clone_from(&f.type_description_hash);
                        }
                    }
                }
            }
            return Ok(Self {
                path: path.to_path_buf(),
                storage: metadata.storage,
                files,
                topics,
                metadata: Some(metadata),
                damage,
            });
        }
        let storage = sniff(path)?;
        let topics = file_topics(path, storage, true, &damage)?;
        Ok(Self {
            path: path.to_path_buf(),
            storage,
            files: vec![path.to_path_buf()],
            metadata: None,
            topics,
            damage,
        })
    }

    /// The path given to [`BagReader::open`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Storage of the bag's files.
    pub fn storage(&self) -> StorageKind {
        self.storage
    }

    /// The storage files, in reading order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// metadata.yaml, when the bag was opened as a directory.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// The bag's topics, in the order the bag lists them.
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// The topic called `name`, if the bag has it.
    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// The rosbag2 SQLite schema version (3 Humble, 4 Jazzy, 1..2 older) of the first file, for .db3
    /// bags; `None` for MCAP.
    pub fn db3_schema_version(&self) -> BagResult<Option<i64>> {
        match (self.storage, self.files.first()) {
            (StorageKind::Sqlite3, Some(f)) => Ok(Some(Db3::open(f)?.schema_version)),
            _ => Ok(None),
        }
    }

    /// Streams the messages that pass `filter`, file after file. Within a file: MCAP with an
    /// intact summary and SQLite in log-time order; other MCAP (no summary, damaged, cut) in file
    /// order. Damage that can be read past is skipped and recorded (see [`BagReader::damage`]); an
    /// error item (a file cut short, an unreadable file) ends that file, and reading goes on with
    /// the bag's next file: every message before the error has been yielded.
    pub fn messages(&self, filter: &ReadFilter) -> Messages {
        Messages {
            storage: self.storage,
            files: self.files.clone(),
            next_file: 0,
            filter: filter.clone(),
            current: None,
            damage: self.damage.clone(),
        }
    }

    /// What was skipped so far as damaged, by [`BagReader::open`] and by every message iterator
    /// of this reader (and its clones), each region once. Read it after iterating: an empty
    /// report means every message of the files read was yielded; [`DamageReport::loses_messages`]
    /// tells a partial result.
    pub fn damage(&self) -> DamageReport {
        self.damage.report()
    }
}

enum FileMessages {
    Indexed(Box<IndexedMessages>),
    Linear(Box<LinearMessages>),
    Db3(Box<Db3Messages>),
}

impl Iterator for FileMessages {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Self::Indexed(m) => m.next(),
            Self::Linear(m) => m.next(),
            Self::Db3(m) => m.next(),
        }
    }
}

/// The message iterator of [`BagReader::messages`].
pub struct Messages {
    storage: StorageKind,
    files: Vec<PathBuf>,
    next_file: usize,
    filter: ReadFilter,
    current: Option<FileMessages>,
    damage: DamageLog,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("files", &self.files)
            .field("next_file", &self.next_file)
            .field("filter", &self.filter)
            .finish_non_exhaustive()
    }
}

impl Messages {
    /// What the reader skipped as damaged so far (the same shared log as [`BagReader::damage`]).
    pub fn damage(&self) -> DamageReport {
        self.damage.report()
    }

    fn open_file(&self, path: &Path) -> BagResult<FileMessages> {
        match self.storage {
            StorageKind::Sqlite3 => Ok(FileMessages::Db3(Box::new(Db3Messages::open(
                path,
                &self.filter,
                self.damage.clone(),
            )?))),
            StorageKind::Mcap => {
                let mut file = McapFile::open(path)?;
                let filter = self.filter.clone();
                let damage = self.damage.clone();
                Ok(match usable_summary(&mut file, &damage)? {
                    Some(summary) => FileMessages::Indexed(Box::new(IndexedMessages::new(
                        file, &summary, filter, damage,
                    ))),
                    None => {
                        FileMessages::Linear(Box::new(LinearMessages::new(file, filter, damage)))
                    }
                })
            }
        }
    }
}

impl Iterator for Messages {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(current) = &mut self.current {
                match current.next() {
                    Some(Ok(m)) => return Some(Ok(m)),
                    Some(Err(e)) => {
                        // The error ends this file; the bag's next file is still read.
                        self.current = None;
                        return Some(Err(e));
                    }
                    None => self.current = None,
                }
            }
            let path = self.files.get(self.next_file)?.clone();
            self.next_file += 1;
            match self.open_file(&path) {
                Ok(m) => self.current = Some(m),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}
