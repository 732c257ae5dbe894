//! Property-based fuzzing of the MCAP reading path: random byte flips (anywhere, and aimed at
//! record headers, chunk headers and the summary, where a near miss matters) and cuts of a small
//! valid bag written by the crate. Whatever the damage, opening and reading never panics, never
//! makes a large allocation, never loops, never invents messages, and never loses a message without
//! saying so (a damage item that loses messages, or an error item).
//!
//! 96 cases by default (a few seconds); more with `PROPTEST_CASES=5000 cargo test -p rsu_bag
//! --test fuzz_mcap`.

// The one unsafe block of the crate's tests: a global allocator that records the largest single
// allocation and otherwise forwards to the system allocator unchanged.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use proptest::sample::Index;
use rsu_bag::{BagMessage, BagReader, BagWriter, ChunkCompression, ReadFilter, WriterOptions};

/// Records the largest allocation since the last reset.
struct LargestAllocation;

static LARGEST_BYTES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards its arguments unchanged to `System`, which upholds the contract.
unsafe impl GlobalAlloc for LargestAllocation {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST_BYTES.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST_BYTES.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST_BYTES.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: LargestAllocation = LargestAllocation;

/// Cases run without `PROPTEST_CASES`.
const DEFAULT_CASES: u32 = 96;
/// No single allocation while reading a damaged ~15 KB file may exceed this (the reader's own
/// buffers are bounded by the file; zstd's decoder context is the largest fixed one).
const ALLOCATION_LIMIT_BYTES: usize = 4 << 20;
/// Messages in the fuzzed bag.
const MESSAGES: u32 = 40;

type Key = (String, i64, Vec<u8>);

struct Original {
    bytes: Vec<u8>,
    keys: Vec<Key>,
    /// Offsets worth aiming at: the first bytes of every top-level record (opcode, length, and the
    /// chunk header fields after them) and of every record inside uncompressed chunks.
    structure: Vec<usize>,
}

fn keys(msgs: &[BagMessage]) -> Vec<Key> {
    msgs.iter()
        .map(|m| (m.topic.clone(), m.log_time_ns, m.data.clone()))
        .collect()
}

fn write_bag(dir: &Path, compression: ChunkCompression) -> PathBuf {
    let mut w = BagWriter::create(
        dir,
        &WriterOptions {
            compression,
            chunk_size_bytes: 900,
        },
    )
    .expect("create");
    w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", "# tf\n", "")
        .expect("add");
    w.add_topic("/points", "sensor_msgs/msg/PointCloud2", "# p\n", "")
        .expect("add");
    w.write("/tf_static", 500, &[0, 1, 0, 0, 9, 9])
        .expect("write");
    for k in 0..MESSAGES {
        let mut data = vec![0u8, 1, 0, 0];
        data.extend_from_slice(&k.to_le_bytes());
        data.extend((0..(20 + (k * 53) % 200)).map(|i| (i * 3 + k) as u8));
        w.write("/points", 1000 + i64::from(k) * 10, &data)
            .expect("write");
    }
    w.finish().expect("finish");
    dir.join("bag_0.mcap")
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// Record starts of an intact file, and of the records inside its uncompressed chunks.
fn structure_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut at = 8;
    while let Some(len) = u64_at(bytes, at + 1) {
        let end = at + 9 + usize::try_from(len).expect("length");
        out.extend(at..(at + 9 + 48).min(end));
        if bytes[at] == 0x06 && bytes.get(at + 9 + 28) == Some(&0) {
            // Uncompressed chunk: its records start after the 40-byte header.
            let mut inner = at + 9 + 40;
            while let Some(len) = u64_at(bytes, inner + 1) {
                out.extend(inner..inner + 9 + 22);
                inner += 9 + usize::try_from(len).expect("length");
                if inner >= end {
                    break;
                }
            }
        }
        if bytes[at] == 0x02 || end >= bytes.len() {
            break;
        }
        at = end;
    }
    out
}

fn original(compression: ChunkCompression) -> &'static Original {
    static NONE: OnceLock<Original> = OnceLock::new();
    static ZSTD: OnceLock<Original> = OnceLock::new();
    let cell = match compression {
        ChunkCompression::None => &NONE,
        _ => &ZSTD,
    };
    cell.get_or_init(|| {
        let tmp = tempfile::tempdir().expect("tempdir");
        let path = write_bag(&tmp.path().join("bag"), compression);
        let bytes = std::fs::read(&path).expect("read");
        let reader = BagReader::open(&path).expect("open");
        let msgs: Vec<BagMessage> = reader
            .messages(&ReadFilter::all())
            .collect::<Result<_, _>>()
            .expect("intact");
        assert_eq!(msgs.len(), MESSAGES as usize + 1);
        let structure = structure_offsets(&bytes);
        Original {
            bytes,
            keys: keys(&msgs),
            structure,
        }
    })
}

/// One byte edit: where (anywhere, or at a structure offset) and the XOR mask.
#[derive(Debug, Clone)]
enum Flip {
    Anywhere(Index, u8),
    Structure(Index, u8),
}

fn flip() -> impl Strategy<Value = Flip> {
    let mask = prop_oneof![(0u32..8).prop_map(|b| 1u8 << b), 1u8..=255];
    prop_oneof![
        (any::<Index>(), mask.clone()).prop_map(|(i, m)| Flip::Anywhere(i, m)),
        (any::<Index>(), mask).prop_map(|(i, m)| Flip::Structure(i, m)),
    ]
}

/// What reading a damaged file gave.
struct Outcome {
    messages: Vec<Key>,
    error_items: usize,
    open_failed: bool,
    reports_loss: bool,
}

fn read(path: &Path, limit: usize) -> Outcome {
    let reader = match BagReader::open(path) {
        Ok(r) => r,
        Err(e) => {
            assert!(
                e.to_string().contains("damaged.mcap"),
                "names the file: {e}"
            );
            return Outcome {
                messages: Vec::new(),
                error_items: 0,
                open_failed: true,
                reports_loss: true,
            };
        }
    };
    let mut messages = Vec::new();
    let mut error_items = 0;
    // Bounded: a reader that loops forever fails here instead of hanging.
    for item in reader.messages(&ReadFilter::all()).take(limit) {
        match item {
            Ok(m) => messages.push((m.topic, m.log_time_ns, m.data)),
            Err(_) => error_items += 1,
        }
    }
    Outcome {
        messages,
        error_items,
        open_failed: false,
        reports_loss: reader.damage().loses_messages(),
    }
}

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    ProptestConfig {
        cases,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn damaged_mcap_never_panics_never_invents_and_never_loses_silently(
        zstd in any::<bool>(),
        flips in prop::collection::vec(flip(), 0..4),
        cut in prop::option::of(any::<Index>()),
    ) {
        let compression = if zstd { ChunkCompression::Zstd } else { ChunkCompression::None };
        let original = original(compression);
        let mut bytes = original.bytes.clone();
        for f in &flips {
            let (at, mask) = match f {
                Flip::Anywhere(i, m) => (i.index(bytes.len()), *m),
                Flip::Structure(i, m) => (*i.get(&original.structure), *m),
            };
            bytes[at] ^= mask;
        }
        if let Some(cut) = &cut {
            bytes.truncate(cut.index(bytes.len()));
        }
        let tmp = tempfile::tempdir().expect("tempdir");
        let path = tmp.path().join("damaged.mcap");
        std::fs::write(&path, &bytes).expect("write");

        LARGEST_BYTES.store(0, Ordering::Relaxed);
        let out = read(&path, 4 * original.keys.len() + 8);
        let largest = LARGEST_BYTES.load(Ordering::Relaxed);
        prop_assert!(largest <= ALLOCATION_LIMIT_BYTES, "largest allocation {} bytes", largest);

        prop_assert!(out.error_items <= 1, "at most one error item (the cut), got {}", out.error_items);
        prop_assert!(out.messages.len() <= original.keys.len());
        // In order, a subsequence of the original, except for at most one message per flipped
        // byte where no CRC covers it (a cut chunk).
        let mut next = 0;
        let mut matched = 0;
        let mut foreign = 0;
        for m in &out.messages {
            match original.keys[next..].iter().position(|o| o == m) {
                Some(p) => {
                    next += p + 1;
                    matched += 1;
                }
                None => foreign += 1,
            }
        }
        prop_assert!(foreign <= flips.len(), "{} foreign messages from {} flips", foreign, flips.len());
        if flips.is_empty() {
            // A cut alone: a prefix.
            prop_assert_eq!(&out.messages[..], &original.keys[..out.messages.len()]);
        }
        if matched < original.keys.len() {
            prop_assert!(
                out.open_failed || out.error_items > 0 || out.reports_loss,
                "{} of {} messages read and no loss reported",
                matched,
                original.keys.len()
            );
        }
    }
}
