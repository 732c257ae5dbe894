//! Damaged files: a file cut at any byte yields every complete message before the cut, then one clear
//! error naming the file and the offset (a zero-byte file: "empty file"); a flipped byte is skipped
//! and reported, never a panic. tests/fault_injection.rs has the damage cases one by one.

use std::path::{Path, PathBuf};

use rsu_bag::{
    BagError, BagMessage, BagReader, BagWriter, ChunkCompression, ReadFilter, WriterOptions,
    fnv1a64,
};

/// A compact identity of a message, so that failures print readably.
fn keys(msgs: &[BagMessage]) -> Vec<(String, i64, usize, u64)> {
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

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

/// Reads a single file: the messages up to the first error, and the error.
fn read_file(path: &Path) -> (Vec<BagMessage>, Option<BagError>) {
    let reader = match BagReader::open(path) {
        Ok(r) => r,
        Err(e) => return (Vec::new(), Some(e)),
    };
    let mut msgs = Vec::new();
    for m in reader.messages(&ReadFilter::all()) {
        match m {
            Ok(m) => msgs.push(m),
            Err(e) => return (msgs, Some(e)),
        }
    }
    (msgs, None)
}

/// End offset in the file of each message's record, for MCAP files with uncompressed chunks: the
/// message bytes are stored contiguously, so each is found after the previous one.
fn record_ends(file: &[u8], msgs: &[BagMessage]) -> Vec<usize> {
    let mut from = 0;
    msgs.iter()
        .map(|m| {
            let pos = file[from..]
                .windows(m.data.len())
                .position(|w| w == m.data.as_slice())
                .expect("message bytes are in the file")
                + from;
            from = pos + m.data.len();
            from
        })
        .collect()
}

fn check_uncompressed_mcap_cut_everywhere(original: &Path, step: usize) {
    let bytes = std::fs::read(original).expect("read");
    let (all, err) = read_file(original);
    assert!(err.is_none(), "intact file reads cleanly: {err:?}");
    assert!(!all.is_empty());
    let ends = record_ends(&bytes, &all);
    let tmp = tempfile::tempdir().expect("tempdir");
    let cut_path = tmp.path().join("cut.mcap");
    let mut cut = 0;
    while cut < bytes.len() {
        std::fs::write(&cut_path, &bytes[..cut]).expect("write cut");
        let (msgs, err) = read_file(&cut_path);
        let complete = ends.iter().filter(|&&e| e <= cut).count();
        assert_eq!(
            msgs.len(),
            complete,
            "cut at {cut}: every complete message before the cut"
        );
        assert_eq!(
            keys(&msgs),
            keys(&all[..complete]),
            "cut at {cut}: same messages, same order"
        );
        match err {
            Some(BagError::Truncated { path, offset_bytes }) => {
                assert_eq!(path, cut_path);
                assert_eq!(
                    offset_bytes, cut as u64,
                    "the error names where the file ends"
                );
            }
            Some(BagError::CorruptMcap { .. }) if cut < 8 => {} // not even the magic
            Some(BagError::EmptyFile { .. }) if cut == 0 => {}
            other => panic!("cut at {cut}: expected Truncated, got {other:?}"),
        }
        cut += step;
    }
}

#[test]
fn rosbags_mcap_cut_every_3_bytes_yields_all_complete_messages_then_truncated() {
    check_uncompressed_mcap_cut_everywhere(&data_dir().join("mcap_humble/mcap_humble.mcap"), 3);
}

fn write_generated(dir: &Path, compression: ChunkCompression) -> PathBuf {
    let mut w = BagWriter::create(
        dir,
        &WriterOptions {
            compression,
            chunk_size_bytes: 1500,
        },
    )
    .expect("create");
    w.add_topic("/points", "sensor_msgs/msg/PointCloud2", "# test\n", "")
        .expect("add");
    w.add_topic("/chatter", "std_msgs/msg/String", "string data\n", "")
        .expect("add");
    for k in 0u32..120 {
        let topic = if k % 3 == 0 { "/chatter" } else { "/points" };
        let mut data = vec![0u8, 1, 0, 0];
        data.extend_from_slice(&k.to_le_bytes());
        // Varying sizes, unique contents.
        data.extend((0..(50 + (k * 37) % 400)).map(|i| (i * 7 + k) as u8));
        w.write(topic, 1_000_000 + i64::from(k) * 1000, &data)
            .expect("write");
    }
    w.finish().expect("finish");
    let name = dir.file_name().and_then(|n| n.to_str()).expect("name");
    dir.join(format!("{name}_0.mcap"))
}

#[test]
fn our_multi_chunk_mcap_cut_every_13_bytes_yields_all_complete_messages_then_truncated() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_generated(&tmp.path().join("gen"), ChunkCompression::None);
    check_uncompressed_mcap_cut_everywhere(&file, 13);
}

#[test]
fn compressed_mcap_cut_anywhere_yields_a_prefix_then_an_error() {
    for (name, compression) in [
        ("zstd", ChunkCompression::Zstd),
        ("lz4", ChunkCompression::Lz4),
    ] {
        let tmp = tempfile::tempdir().expect("tempdir");
        let file = write_generated(&tmp.path().join(name), compression);
        let bytes = std::fs::read(&file).expect("read");
        let (all, err) = read_file(&file);
        assert!(err.is_none());
        let cut_path = tmp.path().join("cut.mcap");
        let mut last_count = 0;
        for cut in (0..bytes.len()).step_by(11) {
            std::fs::write(&cut_path, &bytes[..cut]).expect("write cut");
            let (msgs, err) = read_file(&cut_path);
            assert_eq!(
                keys(&msgs),
                keys(&all[..msgs.len()]),
                "{name} cut at {cut}: a prefix"
            );
            assert!(
                msgs.len() >= last_count,
                "{name} cut at {cut}: more file never gives fewer messages"
            );
            last_count = msgs.len();
            let err = err.unwrap_or_else(|| panic!("{name} cut at {cut}: no error reported"));
            assert!(
                matches!(
                    err,
                    BagError::Truncated { .. } | BagError::CorruptMcap { .. }
                ) || (cut == 0 && matches!(err, BagError::EmptyFile { .. })),
                "{name} cut at {cut}: {err:?}"
            );
            assert!(
                err.to_string().contains("cut.mcap"),
                "the error names the file: {err}"
            );
        }
        // Cut inside the summary: every chunk is complete, so every message comes out.
        std::fs::write(&cut_path, &bytes[..bytes.len() - 1]).expect("write cut");
        let (msgs, err) = read_file(&cut_path);
        assert_eq!(keys(&msgs), keys(&all), "{name}: data section intact");
        assert!(matches!(err, Some(BagError::Truncated { .. })), "{err:?}");
    }
}

#[test]
fn flipped_byte_in_a_chunk_skips_that_chunk_and_is_reported() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_generated(&tmp.path().join("crc"), ChunkCompression::None);
    let mut bytes = std::fs::read(&file).expect("read");
    let (all, _) = read_file(&file);
    let ends = record_ends(&bytes, &all);
    // Damage the payload of message 60; its chunk's CRC no longer matches.
    let target = ends[60] - 10;
    bytes[target] ^= 0x5a;
    std::fs::write(&file, &bytes).expect("write");
    let reader = BagReader::open(&file).expect("open");
    let msgs: Vec<BagMessage> = reader
        .messages(&ReadFilter::all())
        .collect::<Result<_, _>>()
        .expect("damage inside a chunk is not an error item");
    let survivors = keys(&msgs);
    assert!(
        !survivors.contains(&keys(&all[60..61])[0]),
        "the damaged message is not yielded as good"
    );
    assert!(survivors.len() < all.len() && survivors.len() > 60);
    let expected: Vec<_> = keys(&all)
        .into_iter()
        .filter(|k| survivors.contains(k))
        .collect();
    assert_eq!(survivors, expected, "the others, in order");
    let report = reader.damage();
    assert_eq!(report.items.len(), 1, "{report:?}");
    assert_eq!(report.items[0].kind, rsu_bag::DamageKind::ChunkSkipped);
    assert_eq!(
        report.known_messages_lost(),
        (all.len() - msgs.len()) as u64
    );
}

#[test]
fn truncated_db3_yields_a_prefix_then_a_clear_error() {
    for name in ["db3_humble", "db3_jazzy"] {
        let original = data_dir().join(name).join(format!("{name}.db3"));
        let bytes = std::fs::read(&original).expect("read");
        let (all, err) = read_file(&original);
        assert!(err.is_none());
        let tmp = tempfile::tempdir().expect("tempdir");
        let cut_path = tmp.path().join("cut.db3");
        let mut readable = Vec::new();
        for cut in (0..bytes.len()).step_by(509) {
            std::fs::write(&cut_path, &bytes[..cut]).expect("write cut");
            let (msgs, err) = read_file(&cut_path);
            assert_eq!(
                keys(&msgs),
                keys(&all[..msgs.len()]),
                "{name} cut at {cut}: a prefix in order"
            );
            // Every cut loses at least a page: it is always reported, as truncation, naming the file.
            match err {
                Some(BagError::Truncated { path, offset_bytes }) => {
                    assert_eq!(path, cut_path);
                    assert_eq!(offset_bytes, cut as u64);
                }
                Some(BagError::EmptyFile { path, .. }) if cut == 0 => assert_eq!(path, cut_path),
                other => panic!("{name} cut at {cut}: expected Truncated, got {other:?}"),
            }
            readable.push(msgs.len());
        }
        // Rows on whole pages survive: cutting only the last page keeps most messages.
        assert!(readable.iter().any(|&n| n > 0), "{name}: {readable:?}");
    }
}

#[test]
fn flipping_any_byte_of_a_crc_less_rosbags_mcap_never_panics() {
    // rosbags writes chunk CRCs as 0 (none), so damage is only caught by the record structure.
    let original = data_dir().join("mcap_humble/mcap_humble.mcap");
    let bytes = std::fs::read(&original).expect("read");
    let (all, _) = read_file(&original);
    let tmp = tempfile::tempdir().expect("tempdir");
    let damaged = tmp.path().join("flip.mcap");
    for at in (0..bytes.len()).step_by(5) {
        let mut copy = bytes.clone();
        copy[at] ^= 0xff;
        std::fs::write(&damaged, &copy).expect("write");
        let (msgs, _err) = read_file(&damaged);
        assert!(
            msgs.len() <= all.len(),
            "flip at {at}: no invented messages"
        );
        // One flipped byte changes at most one byte of one payload (a flipped log time may reorder
        // messages); no payload is shifted, cut short or invented.
        let mut damaged_payloads = 0;
        for m in &msgs {
            let closest = all
                .iter()
                .filter(|o| o.data.len() == m.data.len())
                .map(|o| m.data.iter().zip(&o.data).filter(|(a, b)| a != b).count())
                .min();
            assert!(
                closest.is_some_and(|d| d <= 1),
                "flip at {at}: payload {closest:?} bytes off"
            );
            damaged_payloads += usize::from(closest != Some(0));
        }
        assert!(damaged_payloads <= 1, "flip at {at}");
    }
}

#[test]
fn flipped_byte_in_a_zstd_chunk_skips_that_chunk_and_is_reported() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_generated(&tmp.path().join("zcrc"), ChunkCompression::Zstd);
    let (all, _) = read_file(&file);
    let mut bytes = std::fs::read(&file).expect("read");
    // A third into the file lies inside the data section (the summary is a small tail).
    let at = bytes.len() / 3;
    bytes[at] ^= 0x10;
    std::fs::write(&file, &bytes).expect("write");
    let reader = BagReader::open(&file).expect("open");
    let msgs: Vec<BagMessage> = reader
        .messages(&ReadFilter::all())
        .collect::<Result<_, _>>()
        .expect("damage inside a chunk is not an error item");
    assert!(msgs.len() < all.len());
    let survivors = keys(&msgs);
    let expected: Vec<_> = keys(&all)
        .into_iter()
        .filter(|k| survivors.contains(k))
        .collect();
    assert_eq!(survivors, expected, "every other chunk, in order");
    assert_eq!(
        reader.damage().known_messages_lost(),
        (all.len() - msgs.len()) as u64
    );
}
