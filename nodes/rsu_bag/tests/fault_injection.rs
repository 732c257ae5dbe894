//! Fault injection: bags written here with the crate's own writer, damaged by byte edits, read back.
//! Each test names the damage and the behaviour, and checks the exact messages that survive
//! (computed from what was written and where the damage is) and the damage report.

use std::path::{Path, PathBuf};

use rsu_bag::{
    BagError, BagMessage, BagReader, BagWriter, ChunkCompression, DamageKind, DamageReport,
    ReadFilter, WriterOptions, fnv1a64,
};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
const OP_MESSAGE_INDEX: u8 = 0x07;
const OP_CHUNK_INDEX: u8 = 0x08;
/// Messages written besides the one /tf_static message.
const MESSAGES: u32 = 120;

type Key = (String, i64, usize, u64);

fn keys(msgs: &[BagMessage]) -> Vec<Key> {
    msgs.iter()
        .map(|m| {
            (
                m.topic.clone(),
                m.log_time_ns,
                m.data.len(),
                fnv1a64(&m.data),
            )
        })
        .collect()
}

/// Writes a bag with one /tf_static message first, then [`MESSAGES`] messages of varying size on
/// /points and /chatter, in small chunks (several chunks, so that one can be damaged alone).
fn write_bag(dir: &Path, compression: ChunkCompression) -> PathBuf {
    let mut w = BagWriter::create(
        dir,
        &WriterOptions {
            compression,
            chunk_size_bytes: 1500,
        },
    )
    .expect("create");
    w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", "# tf\n", "")
        .expect("add");
    w.add_topic("/points", "sensor_msgs/msg/PointCloud2", "# test\n", "")
        .expect("add");
    w.add_topic("/chatter", "std_msgs/msg/String", "string data\n", "")
        .expect("add");
    w.write("/tf_static", 999_000, &[0, 1, 0, 0, 0xaa, 0xbb, 0xcc, 0xdd])
        .expect("write");
    for k in 0..MESSAGES {
        let topic = if k % 3 == 0 { "/chatter" } else { "/points" };
        let mut data = vec![0u8, 1, 0, 0];
        data.extend_from_slice(&k.to_le_bytes());
        // Varying sizes, unique contents (so that each payload is found once in the file).
        data.extend((0..(50 + (k * 37) % 400)).map(|i| (i * 7 + k) as u8));
        w.write(topic, 1_000_000 + i64::from(k) * 1000, &data)
            .expect("write");
    }
    w.finish().expect("finish");
    let name = dir.file_name().and_then(|n| n.to_str()).expect("name");
    dir.join(format!("{name}_0.mcap"))
}

/// One top-level record of an intact MCAP file: `[start, end)` in the file.
#[derive(Debug, Clone, Copy)]
struct Rec {
    opcode: u8,
    start: usize,
    end: usize,
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn records(bytes: &[u8]) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut at = MAGIC.len();
    while at + 9 <= bytes.len() - MAGIC.len() {
        let opcode = bytes[at];
        let end = at + 9 + usize::try_from(u64_at(bytes, at + 1)).expect("length");
        out.push(Rec {
            opcode,
            start: at,
            end,
        });
        if opcode == OP_FOOTER {
            break;
        }
        at = end;
    }
    out
}

fn chunks(bytes: &[u8]) -> Vec<Rec> {
    records(bytes)
        .into_iter()
        .filter(|r| r.opcode == OP_CHUNK)
        .collect()
}

/// Where a chunk's stored records start.
fn chunk_records_start(bytes: &[u8], chunk: Rec) -> usize {
    let name_len = u32_at(bytes, chunk.start + 9 + 28) as usize;
    chunk.start + 9 + 40 + name_len
}

/// The messages the message index records after `chunk` list (independent of the reader).
fn indexed_count(bytes: &[u8], chunk: Rec) -> u64 {
    records(bytes)
        .into_iter()
        .skip_while(|r| r.start < chunk.end)
        .take_while(|r| r.opcode == OP_MESSAGE_INDEX)
        .map(|r| u64::from(u32_at(bytes, r.start + 9 + 2)) / 16)
        .sum()
}

/// Whether the payload of `m` is stored inside `[from, to)` (uncompressed chunks).
fn stored_in(bytes: &[u8], m: &BagMessage, from: usize, to: usize) -> bool {
    bytes[from..to]
        .windows(m.data.len())
        .any(|w| w == m.data.as_slice())
}

/// The summary section: from the footer's summary start to the footer.
fn summary_range(bytes: &[u8]) -> (usize, usize) {
    let footer = bytes.len() - MAGIC.len() - 29;
    assert_eq!(bytes[footer], OP_FOOTER);
    let start = usize::try_from(u64_at(bytes, footer + 9)).expect("summary start");
    assert!(start > 0, "the writer writes a summary");
    (start, footer)
}

/// Zeroes the footer's summary CRC, as writers that compute none leave it.
fn zero_summary_crc(bytes: &mut [u8]) {
    let footer = bytes.len() - MAGIC.len() - 29;
    bytes[footer + 25..footer + 29].fill(0);
}

/// Reads every message; panics on an error item (damage that can be read past is none).
fn read_all(path: &Path) -> (BagReader, Vec<BagMessage>) {
    let reader = BagReader::open(path).expect("open");
    let msgs = reader
        .messages(&ReadFilter::all())
        .collect::<Result<Vec<_>, _>>()
        .expect("no error item");
    (reader, msgs)
}

fn kinds(report: &DamageReport) -> Vec<DamageKind> {
    report.items.iter().map(|d| d.kind).collect()
}

struct Case {
    _tmp: tempfile::TempDir,
    path: PathBuf,
    bytes: Vec<u8>,
    all: Vec<BagMessage>,
}

fn case(compression: ChunkCompression) -> Case {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = write_bag(&tmp.path().join("bag"), compression);
    let bytes = std::fs::read(&path).expect("read");
    let (reader, all) = read_all(&path);
    assert_eq!(all.len(), MESSAGES as usize + 1);
    assert!(reader.damage().is_empty());
    assert!(chunks(&bytes).len() >= 5, "several chunks");
    Case {
        _tmp: tmp,
        path,
        bytes,
        all,
    }
}

impl Case {
    fn write(&self, bytes: &[u8]) {
        std::fs::write(&self.path, bytes).expect("write damaged");
    }

    /// The messages stored outside `chunk` (uncompressed chunks).
    fn outside(&self, chunk: Rec) -> Vec<Key> {
        let inside: Vec<&BagMessage> = self
            .all
            .iter()
            .filter(|m| stored_in(&self.bytes, m, chunk.start, chunk.end))
            .collect();
        assert!(!inside.is_empty());
        let lost = keys(&inside.into_iter().cloned().collect::<Vec<_>>());
        keys(&self.all)
            .into_iter()
            .filter(|k| !lost.contains(k))
            .collect()
    }
}

#[test]
fn flipped_byte_in_middle_chunk_skips_only_that_chunk() {
    let c = case(ChunkCompression::None);
    let all_chunks = chunks(&c.bytes);
    let middle = all_chunks[all_chunks.len() / 2];
    let expected = c.outside(middle);
    let mut bytes = c.bytes.clone();
    let at = (chunk_records_start(&bytes, middle) + middle.end) / 2;
    bytes[at] ^= 0x20;
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), expected, "every message of the other chunks");
    let lost = (c.all.len() - expected.len()) as u64;
    assert!(lost > 0 && expected.len() > c.all.len() / 2);
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::ChunkSkipped], "{report:?}");
    let d = &report.items[0];
    assert_eq!(d.offset_bytes, middle.start as u64);
    assert_eq!(d.length_bytes, (middle.end - middle.start) as u64);
    assert_eq!(d.messages_lost, Some(lost));
    assert!(d.reason.contains("CRC"), "{}", d.reason);
    assert!(report.loses_messages());
    assert_eq!(report.known_messages_lost(), lost);
    // The topic listing comes from the (intact) summary: the counts of what was written.
    assert_eq!(reader.topic("/tf_static").map(|t| t.message_count), Some(1));
}

#[test]
fn flipped_byte_in_middle_chunk_without_usable_summary_skips_only_that_chunk() {
    // The same damage read by the linear path (the summary is damaged too).
    let c = case(ChunkCompression::None);
    let all_chunks = chunks(&c.bytes);
    let middle = all_chunks[all_chunks.len() / 2];
    let expected = c.outside(middle);
    let mut bytes = c.bytes.clone();
    let at = (chunk_records_start(&bytes, middle) + middle.end) / 2;
    bytes[at] ^= 0x20;
    let (summary_start, footer) = summary_range(&bytes);
    bytes[(summary_start + footer) / 2] ^= 0x01;
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), expected);
    let report = reader.damage();
    assert_eq!(
        kinds(&report),
        [DamageKind::SummaryIgnored, DamageKind::ChunkSkipped],
        "{report:?}"
    );
    let d = &report.items[1];
    assert_eq!(d.offset_bytes, middle.start as u64);
    assert_eq!(
        d.messages_lost,
        Some((c.all.len() - expected.len()) as u64),
        "counted from the message indexes after the chunk"
    );
    // Topics listed by the scan: the damaged chunk's messages are not counted.
    let counted: u64 = reader.topics().iter().map(|t| t.message_count).sum();
    assert_eq!(counted, expected.len() as u64);
}

#[test]
fn flipped_byte_in_middle_zstd_chunk_skips_only_that_chunk() {
    let c = case(ChunkCompression::Zstd);
    let all_chunks = chunks(&c.bytes);
    let middle = all_chunks[all_chunks.len() / 2];
    let in_chunk = indexed_count(&c.bytes, middle);
    assert!(in_chunk > 0);
    let mut bytes = c.bytes.clone();
    let at = (chunk_records_start(&bytes, middle) + middle.end) / 2;
    bytes[at] ^= 0x10;
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(msgs.len() as u64, c.all.len() as u64 - in_chunk);
    let survivors = keys(&msgs);
    let in_order: Vec<Key> = keys(&c.all)
        .into_iter()
        .filter(|k| survivors.contains(k))
        .collect();
    assert_eq!(survivors, in_order, "a subset of the original, in order");
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::ChunkSkipped], "{report:?}");
    assert_eq!(report.items[0].offset_bytes, middle.start as u64);
    assert_eq!(report.items[0].messages_lost, Some(in_chunk));
}

#[test]
fn flipped_byte_in_summary_reads_every_message_linearly() {
    let c = case(ChunkCompression::Zstd);
    let (summary_start, footer) = summary_range(&c.bytes);
    let mut bytes = c.bytes.clone();
    bytes[(summary_start + footer) / 2] ^= 0x04;
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), keys(&c.all), "every message, none lost");
    assert_eq!(reader.topic("/tf_static").map(|t| t.message_count), Some(1));
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::SummaryIgnored], "{report:?}");
    assert!(report.items[0].reason.contains("summary CRC mismatch"));
    assert_eq!(report.items[0].offset_bytes, summary_start as u64);
    assert!(!report.loses_messages(), "nothing was lost");
}

/// Flips the lowest bit of the first chunk index entry's chunk start offset.
fn flip_first_chunk_index_offset(bytes: &mut [u8]) {
    let (summary_start, _) = summary_range(bytes);
    let first = records(bytes)
        .into_iter()
        .find(|r| r.opcode == OP_CHUNK_INDEX && r.start >= summary_start)
        .expect("a chunk index");
    // Body: message start time, message end time, chunk start offset, ...
    bytes[first.start + 9 + 16] ^= 0x01;
}

#[test]
fn flipped_bit_in_first_chunk_index_entry_reads_every_message() {
    let c = case(ChunkCompression::Zstd);
    let mut bytes = c.bytes.clone();
    flip_first_chunk_index_offset(&mut bytes);
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), keys(&c.all));
    assert!(reader.topic("/tf_static").is_some());
    assert_eq!(kinds(&reader.damage()), [DamageKind::SummaryIgnored]);
}

#[test]
fn flipped_bit_in_first_chunk_index_entry_without_summary_crc_reads_every_message() {
    // A writer that computes no summary CRC: the chunk index check against the chunk header
    // catches the damage.
    let c = case(ChunkCompression::Zstd);
    let mut bytes = c.bytes.clone();
    zero_summary_crc(&mut bytes);
    flip_first_chunk_index_offset(&mut bytes);
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), keys(&c.all));
    let tf: Vec<&BagMessage> = msgs.iter().filter(|m| m.topic == "/tf_static").collect();
    assert_eq!(tf.len(), 1, "/tf_static is read");
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::SummaryIgnored], "{report:?}");
    let first_chunk = chunks(&c.bytes)[0];
    assert!(
        report.items[0]
            .reason
            .contains(&format!("chunk at byte {}", first_chunk.start + 1)),
        "{}",
        report.items[0].reason
    );
}

/// A change made to a record length.
type LengthEdit = fn(u64) -> u64;

/// Overwrites the record length of `chunk`.
fn set_record_length(bytes: &mut [u8], chunk: Rec, len: u64) {
    bytes[chunk.start + 1..chunk.start + 9].copy_from_slice(&len.to_le_bytes());
}

#[test]
fn corrupted_chunk_length_is_repaired_from_the_chunk_header_and_named() {
    let corruptions: [(&str, LengthEdit); 3] = [
        ("high bit", |n| n | (1 << 40)),
        ("too short", |n| n - 100),
        ("too long", |n| n + 7),
    ];
    for (label, corrupt) in corruptions {
        let c = case(ChunkCompression::Zstd);
        let all_chunks = chunks(&c.bytes);
        let middle = all_chunks[all_chunks.len() / 2];
        let mut bytes = c.bytes.clone();
        let len = (middle.end - middle.start - 9) as u64;
        set_record_length(&mut bytes, middle, corrupt(len));
        c.write(&bytes);

        let (reader, msgs) = read_all(&c.path);
        assert_eq!(keys(&msgs), keys(&c.all), "{label}: every message");
        let report = reader.damage();
        assert_eq!(
            kinds(&report),
            [DamageKind::SummaryIgnored, DamageKind::RecordRepaired],
            "{label}: {report:?}"
        );
        let (summary_start, _) = summary_range(&c.bytes);
        assert_eq!(report.items[0].offset_bytes, summary_start as u64);
        assert!(
            report.items[0]
                .reason
                .contains(&format!("chunk at byte {}", middle.start)),
            "{label}: {}",
            report.items[0]
        );
        assert_eq!(report.items[1].offset_bytes, middle.start as u64);
        assert!(
            report.items[1]
                .reason
                .contains(&format!("record length {}", corrupt(len)))
        );
        assert!(!report.loses_messages());
    }
}

#[test]
fn corrupted_chunk_length_in_a_cut_file_is_not_reported_as_truncation_there() {
    let c = case(ChunkCompression::Zstd);
    let all_chunks = chunks(&c.bytes);
    let middle = all_chunks[all_chunks.len() / 2];
    let last = *all_chunks.last().expect("chunks");
    let mut bytes = c.bytes.clone();
    let len = (middle.end - middle.start - 9) as u64;
    set_record_length(&mut bytes, middle, len | (1 << 33));
    // Cut inside the last chunk: its messages are lost, the others are not.
    let cut = (last.start + last.end) / 2;
    bytes.truncate(cut);
    c.write(&bytes);

    let reader = BagReader::open(&c.path).expect("open");
    let mut msgs = Vec::new();
    let mut errors = Vec::new();
    for m in reader.messages(&ReadFilter::all()) {
        match m {
            Ok(m) => msgs.push(m),
            Err(e) => errors.push(e),
        }
    }
    let in_last = indexed_count(&c.bytes, last) as usize;
    assert_eq!(keys(&msgs), keys(&c.all[..c.all.len() - in_last]));
    assert_eq!(errors.len(), 1);
    match &errors[0] {
        BagError::Truncated { offset_bytes, .. } => assert_eq!(*offset_bytes, cut as u64),
        other => panic!("expected Truncated at the cut, got {other:?}"),
    }
    let report = reader.damage();
    assert_eq!(
        kinds(&report),
        [DamageKind::RecordRepaired, DamageKind::Truncated],
        "{report:?}"
    );
    assert_eq!(report.items[0].offset_bytes, middle.start as u64);
    assert_eq!(report.items[1].offset_bytes, last.start as u64);
}

#[test]
fn damaged_message_index_opcode_loses_no_message() {
    let c = case(ChunkCompression::None);
    let index = records(&c.bytes)
        .into_iter()
        .filter(|r| r.opcode == OP_MESSAGE_INDEX)
        .nth(3)
        .expect("message indexes");
    let mut bytes = c.bytes.clone();
    bytes[index.start] = 0x55;
    c.write(&bytes);

    let (reader, msgs) = read_all(&c.path);
    assert_eq!(keys(&msgs), keys(&c.all));
    let report = reader.damage();
    assert_eq!(
        kinds(&report),
        [DamageKind::SummaryIgnored, DamageKind::BytesSkipped],
        "{report:?}"
    );
    let skipped = &report.items[1];
    assert_eq!(skipped.offset_bytes, index.start as u64);
    assert_eq!(skipped.length_bytes, (index.end - index.start) as u64);
    assert!(skipped.reason.contains("unknown opcode 0x55"));
}

#[test]
fn zero_byte_file_says_empty_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    for name in ["empty.mcap", "empty.db3", "empty"] {
        let path = tmp.path().join(name);
        std::fs::write(&path, b"").expect("write");
        let err = BagReader::open(&path).expect_err("empty");
        assert!(matches!(err, BagError::EmptyFile { .. }), "{name}: {err:?}");
        let text = err.to_string();
        assert!(text.contains("empty file"), "{text}");
        assert!(text.contains(name), "names the file: {text}");
    }
}

#[test]
fn empty_but_valid_magic_file_says_empty_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("magic.mcap");
    for content in [MAGIC.to_vec(), [MAGIC, MAGIC].concat()] {
        std::fs::write(&path, &content).expect("write");
        let err = BagReader::open(&path).expect_err("no records");
        assert!(matches!(err, BagError::EmptyFile { .. }), "{err:?}");
        assert!(err.to_string().contains("empty file"), "{err}");
        assert!(err.to_string().contains("magic.mcap"), "{err}");
    }
    // A complete MCAP without a single topic is a valid, empty bag: no error, no damage.
    let dir = tmp.path().join("nothing");
    BagWriter::create(&dir, &WriterOptions::default())
        .expect("create")
        .finish()
        .expect("finish");
    let (reader, msgs) = read_all(&dir.join("nothing_0.mcap"));
    assert!(msgs.is_empty() && reader.topics().is_empty());
    assert!(reader.damage().is_empty());
}

#[test]
fn non_sqlite_db3_is_a_clear_error_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("notes.db3");
    std::fs::write(
        &path,
        "this is not a database, just some text that is long enough ".repeat(4),
    )
    .expect("write");
    let err = BagReader::open(&path).expect_err("not SQLite");
    assert!(matches!(err, BagError::NotARosbag2Db { .. }), "{err:?}");
    assert!(err.to_string().contains("notes.db3"), "{err}");
    assert!(err.to_string().contains("not an SQLite"), "{err}");
}

#[test]
fn db3_rows_with_damaged_columns_are_skipped_and_the_others_yielded() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("rows.db3");
    let conn = rusqlite::Connection::open(&path).expect("create");
    conn.execute_batch(
        "CREATE TABLE schema(schema_version INTEGER, ros_distro TEXT);
         INSERT INTO schema VALUES (3, 'humble');
         CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, serialization_format TEXT, offered_qos_profiles TEXT);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);
         CREATE INDEX timestamp_idx ON messages (timestamp ASC);
         INSERT INTO topics VALUES (1, '/a', 'std_msgs/msg/String', 'cdr', '');",
    )
    .expect("schema");
    for i in 0..10i64 {
        conn.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (1, ?1, ?2)",
            rusqlite::params![100 + i, vec![0u8, 1, 0, 0, i as u8]],
        )
        .expect("insert");
    }
    // Damaged rows: data NULL, data an integer, topic id text.
    conn.execute_batch(
        "UPDATE messages SET data = NULL WHERE id = 3;
         UPDATE messages SET data = 42 WHERE id = 6;
         UPDATE messages SET topic_id = 'x' WHERE id = 8;",
    )
    .expect("damage");
    drop(conn);

    let (reader, msgs) = read_all(&path);
    let times: Vec<i64> = msgs.iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times, [100, 101, 103, 104, 106, 108, 109]);
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::RowSkipped; 3], "{report:?}");
    let ids: Vec<u64> = report.items.iter().map(|d| d.offset_bytes).collect();
    assert_eq!(ids, [3, 6, 8]);
    assert_eq!(report.known_messages_lost(), 3);
}

/// Byte offsets in tests/data/db3_humble/db3_humble.db3 (16 messages, 4 KiB pages) where an XOR
/// with 0x41 damages SQLite's page structure (found by flipping every 97th byte): the first makes
/// the ordered scan fail with "database disk image is malformed" after two rows, the second changes
/// one cell's rowid so that a scan misses that row without any SQLite error.
const DB3_MALFORMED_PAGE_AT: usize = 24_541;
const DB3_HIDDEN_ROW_AT: usize = 25_220;

#[test]
fn flipped_byte_in_a_db3_page_yields_the_other_rows_and_counts_the_missing() {
    let original =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/db3_humble/db3_humble.db3");
    let bytes = std::fs::read(&original).expect("read");
    let (_, all) = read_all(&original);
    assert_eq!(all.len(), 16);
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("damaged.db3");

    let mut damaged = bytes.clone();
    damaged[DB3_MALFORMED_PAGE_AT] ^= 0x41;
    std::fs::write(&path, &damaged).expect("write");
    let (reader, msgs) = read_all(&path);
    assert_eq!(
        keys(&msgs),
        keys(&all),
        "every row is still reachable by id"
    );
    assert!(!reader.damage().loses_messages(), "{:?}", reader.damage());

    let mut damaged = bytes.clone();
    damaged[DB3_HIDDEN_ROW_AT] ^= 0x41;
    std::fs::write(&path, &damaged).expect("write");
    let (reader, msgs) = read_all(&path);
    assert_eq!(msgs.len(), all.len() - 1);
    let survivors = keys(&msgs);
    assert!(survivors.iter().all(|k| keys(&all).contains(k)));
    let report = reader.damage();
    assert_eq!(kinds(&report), [DamageKind::RowSkipped], "{report:?}");
    assert_eq!(report.known_messages_lost(), 1);
    assert!(
        report.items[0].reason.contains("SQLite counts 16"),
        "{}",
        report.items[0].reason
    );
}
