//! Fuzz tests of the PCD and KITTI readers: near-miss inputs (a valid file with one header value
//! or a few bytes changed) must never panic, must keep every count true, and must never allocate
//! more than a bound proportional to the input size.
//!
//! Run alone: `cargo test -p rsu_perception --test io_fuzz` (add `--release` for speed); more cases
//! with `PROPTEST_CASES=5000`. Failing cases proptest finds are kept in `tests/io_fuzz.txt`.

mod alloc_meter;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use rsu_perception::io::kitti::parse_kitti;
use rsu_perception::io::lzf;
use rsu_perception::io::pcd::{PcdCloud, parse_pcd};

#[global_allocator]
static METER: alloc_meter::Meter = alloc_meter::Meter;

/// Cases per property unless `PROPTEST_CASES` says otherwise (the whole file runs in seconds).
const DEFAULT_CASES: u32 = 256;
/// Fixed allowance for small bookkeeping allocations (header lines, error messages), bytes.
const SLACK_BYTES: usize = 64 * 1024;
/// Heap allowed per input byte for ascii and binary PCD and KITTI: the cloud (22 bytes per point
/// plus 8 per extra field) never needs more than a few bytes per input byte.
const BYTES_PER_INPUT_BYTE: usize = 32;

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    ProptestConfig {
        cases,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("txt"))),
        ..ProptestConfig::default()
    }
}

/// Header values that sit on the edges of every check: zero, small, 32-bit and 64-bit limits,
/// values whose products with small sizes wrap, and the huge COUNT.
fn edge_value() -> impl Strategy<Value = u128> {
    let m = u128::from(u64::MAX);
    prop_oneof![
        prop::sample::select(vec![
            0,
            1,
            2,
            3,
            4,
            7,
            8,
            9,
            255,
            65_535,
            65_536,
            98_000_000,
            (1 << 31) - 1,
            1 << 31,
            (1 << 32) - 1,
            1 << 32,
            (1 << 32) + 1,
            1 << 62,
            1 << 63,
            m / 8 + 1,
            m / 4 + 1,
            m / 2,
            m - 1,
            m,
            m + 1,
        ]),
        any::<u64>().prop_map(u128::from),
    ]
}

#[test]
fn fuzz_meter_sees_this_threads_allocations() {
    let (v, peak) = alloc_meter::peak_bytes_during(|| vec![1_u8; 1 << 20]);
    assert!(peak >= 1 << 20, "{peak}");
    drop(v);
    let ((), peak) = alloc_meter::peak_bytes_during(|| ());
    assert_eq!(peak, 0);
}

// --- PCD ------------------------------------------------------------------------------------------

/// One declared PCD field.
#[derive(Debug, Clone)]
struct FieldSpec {
    name: &'static str,
    kind: char,
    size: usize,
    count: usize,
}

/// (TYPE, SIZE) pairs binary PCD accepts.
const KINDS: [(char, usize); 10] = [
    ('F', 4),
    ('F', 8),
    ('I', 1),
    ('I', 2),
    ('I', 4),
    ('I', 8),
    ('U', 1),
    ('U', 2),
    ('U', 4),
    ('U', 8),
];

fn kind() -> impl Strategy<Value = (char, usize)> {
    prop::sample::select(KINDS.to_vec())
}

/// x, y, z plus up to four other fields (channels and extras, some with COUNT > 1), in random order.
fn field_specs() -> impl Strategy<Value = Vec<FieldSpec>> {
    let coord = prop::sample::select(vec![('F', 4), ('F', 8), ('I', 2), ('U', 1), ('I', 4)]);
    (
        [coord.clone(), coord.clone(), coord],
        prop::sample::subsequence(vec!["intensity", "ring", "t", "pad", "range"], 0..=4),
        prop::collection::vec((kind(), 1_usize..4), 4),
        prop::collection::vec(any::<u8>(), 8),
    )
        .prop_map(|(xyz, others, kinds, order)| {
            let mut fields: Vec<FieldSpec> = ["x", "y", "z"]
                .iter()
                .zip(xyz)
                .map(|(name, (kind, size))| FieldSpec {
                    name,
                    kind,
                    size,
                    count: 1,
                })
                .collect();
            for (name, ((kind, size), count)) in others.into_iter().zip(kinds) {
                let count = if name == "pad" { count } else { 1 };
                fields.push(FieldSpec {
                    name,
                    kind,
                    size,
                    count,
                });
            }
            let mut keyed: Vec<(u8, FieldSpec)> = order.into_iter().zip(fields).collect();
            keyed.sort_by_key(|(k, f)| (*k, f.name));
            keyed.into_iter().map(|(_, f)| f).collect()
        })
}

/// A valid PCD file as parts, so header values can be mutated before rendering.
#[derive(Debug, Clone)]
struct PcdSpec {
    fields: Vec<FieldSpec>,
    width: usize,
    height: usize,
    encoding: &'static str,
    /// Per point, per flat element: a value every field type holds exactly (NaN only in floats).
    values: Vec<Vec<f64>>,
}

fn pcd_spec() -> impl Strategy<Value = PcdSpec> {
    (
        field_specs(),
        0_usize..9,
        1_usize..3,
        prop::sample::select(vec!["ascii", "binary", "binary_compressed"]),
    )
        .prop_flat_map(|(fields, width, height, encoding)| {
            let elems: Vec<bool> = fields
                .iter()
                .flat_map(|f| std::iter::repeat_n(f.kind == 'F', f.count))
                .collect();
            let value = |float: bool| {
                if float {
                    prop_oneof![8 => (0_u8..100).prop_map(f64::from), 1 => Just(f64::NAN)].boxed()
                } else {
                    (0_u8..100).prop_map(f64::from).boxed()
                }
            };
            let point: Vec<_> = elems.iter().map(|&f| value(f)).collect();
            prop::collection::vec(point, width * height).prop_map(move |values| PcdSpec {
                fields: fields.clone(),
                width,
                height,
                encoding,
                values,
            })
        })
}

/// The header lines of a spec, as (key, values), in file order.
fn header_lines(s: &PcdSpec) -> Vec<(&'static str, Vec<String>)> {
    let list = |f: &dyn Fn(&FieldSpec) -> String| s.fields.iter().map(f).collect();
    vec![
        ("VERSION", vec!["0.7".into()]),
        ("FIELDS", list(&|f| f.name.to_owned())),
        ("SIZE", list(&|f| f.size.to_string())),
        ("TYPE", list(&|f| f.kind.to_string())),
        ("COUNT", list(&|f| f.count.to_string())),
        ("WIDTH", vec![s.width.to_string()]),
        ("HEIGHT", vec![s.height.to_string()]),
        (
            "VIEWPOINT",
            "0 0 0 1 0 0 0".split(' ').map(String::from).collect(),
        ),
        ("POINTS", vec![(s.width * s.height).to_string()]),
        ("DATA", vec![s.encoding.into()]),
    ]
}

fn put(out: &mut Vec<u8>, kind: char, size: usize, v: f64) {
    match (kind, size) {
        ('F', 4) => out.extend_from_slice(&(v as f32).to_le_bytes()),
        ('F', _) => out.extend_from_slice(&v.to_le_bytes()),
        _ => out.extend_from_slice(&(v as i64).to_le_bytes()[..size]),
    }
}

/// The data section of a spec.
fn data_bytes(s: &PcdSpec) -> Vec<u8> {
    let elems: Vec<&FieldSpec> = s
        .fields
        .iter()
        .flat_map(|f| std::iter::repeat_n(f, f.count))
        .collect();
    let mut out = Vec::new();
    match s.encoding {
        "ascii" => {
            for p in &s.values {
                let toks: Vec<String> = p.iter().map(|v| v.to_string()).collect();
                out.extend_from_slice(toks.join(" ").as_bytes());
                out.push(b'\n');
            }
        }
        "binary" => {
            for p in &s.values {
                for (f, v) in elems.iter().zip(p) {
                    put(&mut out, f.kind, f.size, *v);
                }
            }
        }
        _ => {
            // Field-major: every point's elements of field 0, then field 1, ...
            let mut raw = Vec::new();
            let mut first = 0;
            for f in &s.fields {
                for p in &s.values {
                    for v in &p[first..first + f.count] {
                        put(&mut raw, f.kind, f.size, *v);
                    }
                }
                first += f.count;
            }
            let block = lzf::compress(&raw);
            out.extend_from_slice(&(block.len() as u32).to_le_bytes());
            out.extend_from_slice(&(raw.len() as u32).to_le_bytes());
            out.extend_from_slice(&block);
        }
    }
    out
}

fn render(lines: &[(&'static str, Vec<String>)], data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for (k, v) in lines {
        out.extend_from_slice(format!("{k} {}\n", v.join(" ")).as_bytes());
    }
    out.extend_from_slice(data);
    out
}

/// One way to turn a valid file into a near miss.
#[derive(Debug, Clone)]
enum PcdMutation {
    /// Replace value `index` of header line `line` with `value`.
    HeaderValue {
        line: usize,
        index: usize,
        value: u128,
    },
    /// Remove header line `line`.
    DropLine { line: usize },
    /// Swap the DATA keyword for another encoding (the data stays as it was).
    Encoding(&'static str),
    /// Set `count` bytes from byte `at` (a fraction of the file, per 1024) to `value`.
    Bytes { at: u16, count: usize, value: u8 },
    /// Keep only the first `keep` per 1024 of the file.
    Truncate { keep: u16 },
    /// Overwrite the binary_compressed size words with edge values.
    CompressedSizes {
        compressed: u128,
        uncompressed: u128,
    },
}

fn pcd_mutation() -> impl Strategy<Value = PcdMutation> {
    // Lines 2..=8 carry the numbers (SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS).
    prop_oneof![
        6 => (2_usize..9, 0_usize..8, edge_value())
            .prop_map(|(line, index, value)| PcdMutation::HeaderValue { line, index, value }),
        1 => (0_usize..10).prop_map(|line| PcdMutation::DropLine { line }),
        1 => prop::sample::select(vec!["ascii", "binary", "binary_compressed", "bogus"])
            .prop_map(PcdMutation::Encoding),
        2 => (any::<u16>(), 1_usize..4, any::<u8>())
            .prop_map(|(at, count, value)| PcdMutation::Bytes { at: at % 1024, count, value }),
        1 => (0_u16..1024).prop_map(|keep| PcdMutation::Truncate { keep }),
        2 => (edge_value(), edge_value())
            .prop_map(|(compressed, uncompressed)| PcdMutation::CompressedSizes { compressed, uncompressed }),
    ]
}

/// Applies mutations: header and data-word ones first, then byte-level ones to the rendered file.
/// `None` when one does not apply to this spec (the case is skipped).
fn mutate(spec: &PcdSpec, ms: &[PcdMutation]) -> Option<Vec<u8>> {
    let mut lines = header_lines(spec);
    let mut data = data_bytes(spec);
    for m in ms {
        match m {
            PcdMutation::HeaderValue { line, index, value } => {
                let values = &mut lines.get_mut(*line)?.1;
                let i = index % values.len().max(1);
                *values.get_mut(i)? = value.to_string();
            }
            PcdMutation::DropLine { line } => {
                if *line < lines.len() {
                    lines.remove(*line);
                }
            }
            PcdMutation::Encoding(e) => {
                let data_line = lines.iter_mut().find(|(k, _)| *k == "DATA")?;
                data_line.1 = vec![(*e).to_owned()];
            }
            PcdMutation::CompressedSizes {
                compressed,
                uncompressed,
            } => {
                if spec.encoding != "binary_compressed" {
                    return None;
                }
                // The words are u32: an edge value is taken modulo 2^32.
                data[..4].copy_from_slice(&(*compressed as u32).to_le_bytes());
                data[4..8].copy_from_slice(&(*uncompressed as u32).to_le_bytes());
            }
            PcdMutation::Bytes { .. } | PcdMutation::Truncate { .. } => {}
        }
    }
    let mut f = render(&lines, &data);
    for m in ms {
        match m {
            PcdMutation::Bytes { at, count, value } => {
                let start = f.len() * usize::from(*at) / 1024;
                let end = (start + count).min(f.len());
                f[start..end].iter_mut().for_each(|b| *b = *value);
            }
            PcdMutation::Truncate { keep } => f.truncate(f.len() * usize::from(*keep) / 1024),
            _ => {}
        }
    }
    Some(f)
}

/// The error variant's name (`DataLength`, ...), or `Ok`.
fn outcome_name(file: &[u8]) -> String {
    match parse_pcd(file) {
        Ok(_) => "Ok".into(),
        Err(e) => format!("{e:?}")
            .split(|c: char| !c.is_alphanumeric())
            .next()
            .unwrap_or_default()
            .to_owned(),
    }
}

/// The near-miss strategy reaches every size check, not only the first one: run it from a fixed
/// seed and collect which outcomes it produces.
#[test]
fn fuzz_pcd_near_misses_reach_every_size_check() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::{RngAlgorithm, TestRng, TestRunner};
    const SEED: [u8; 32] = *b"rsu-autolabel pcd near-miss seed";
    let mut runner = TestRunner::new_with_rng(
        ProptestConfig::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &SEED),
    );
    let strategy = (pcd_spec(), prop::collection::vec(pcd_mutation(), 1..4));
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..20_000 {
        let (spec, ms) = strategy.new_tree(&mut runner).expect("generate").current();
        if let Some(file) = mutate(&spec, &ms) {
            seen.insert(outcome_name(&file));
        }
    }
    for expected in [
        "Ok",
        "Header",
        "MissingKey",
        "Data",
        "DataLength",
        "Lzf",
        "FieldExceedsData",
        "RecordOverflow",
        "PointCountOverflow",
        "DataSizeOverflow",
        "AsciiTooShort",
        "CompressedSizeImpossible",
    ] {
        assert!(
            seen.contains(expected),
            "{expected} never reached; saw {seen:?}"
        );
    }
}

/// Parses under the meter and checks the properties every outcome must have; the cloud when the
/// file was accepted.
fn check_pcd(file: &[u8]) -> Result<Option<PcdCloud>, TestCaseError> {
    let (result, peak) = alloc_meter::peak_bytes_during(|| parse_pcd(file));
    // binary_compressed data may legitimately expand up to LZF's maximum ratio.
    let compressed = file
        .windows(17)
        .any(|w| w.eq_ignore_ascii_case(b"binary_compressed"));
    let per_byte = if compressed {
        BYTES_PER_INPUT_BYTE * lzf::MAX_EXPANSION
    } else {
        BYTES_PER_INPUT_BYTE
    };
    let bound = per_byte * file.len() + SLACK_BYTES;
    prop_assert!(
        peak <= bound,
        "{} input bytes made the reader hold {} bytes (bound {}): {:?}",
        file.len(),
        peak,
        bound,
        result.as_ref().map(|p| p.cloud.len())
    );
    if let Ok(pcd) = &result {
        prop_assert!(pcd.cloud.validate().is_ok());
        prop_assert_eq!(
            pcd.cloud.len() + pcd.dropped_non_finite,
            pcd.header.points,
            "every declared point is kept or counted as dropped"
        );
        for v in pcd.extra.values() {
            prop_assert_eq!(v.len(), pcd.cloud.len());
        }
    }
    Ok(result.ok())
}

proptest! {
    #![proptest_config(config())]

    /// The starting points of the near misses are accepted, with true counts (so mutations
    /// start from the accepted branch, not from an input rejected at the first check).
    #[test]
    fn fuzz_pcd_valid_files_parse_with_true_counts(spec in pcd_spec()) {
        let file = render(&header_lines(&spec), &data_bytes(&spec));
        let Some(pcd) = check_pcd(&file)? else {
            let e = parse_pcd(&file).err().map(|e| e.to_string());
            return Err(TestCaseError::fail(format!("valid file rejected: {e:?}")));
        };
        let nan = spec.values.iter().filter(|p| {
            let mut first = 0;
            spec.fields.iter().any(|f| {
                let at = first;
                first += f.count;
                ["x", "y", "z"].contains(&f.name) && p[at].is_nan()
            })
        }).count();
        prop_assert_eq!(pcd.dropped_non_finite, nan);
        prop_assert_eq!(pcd.cloud.len(), spec.values.len() - nan);
    }

    /// One to three of: a header value, a few bytes, the DATA keyword or the compressed sizes changed.
    #[test]
    fn fuzz_pcd_near_misses_never_panic_or_overallocate(
        spec in pcd_spec(),
        ms in prop::collection::vec(pcd_mutation(), 1..4),
    ) {
        let Some(file) = mutate(&spec, &ms) else {
            return Ok(());
        };
        check_pcd(&file)?;
    }

    /// Random header text around a valid skeleton: keys, values and junk tokens.
    #[test]
    fn fuzz_pcd_random_headers_never_panic_or_overallocate(
        lines in prop::collection::vec(
            (
                prop::sample::select(vec!["FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "POINTS", "VIEWPOINT", "DATA", "#", "version"]),
                prop::collection::vec(
                    prop_oneof![
                        edge_value().prop_map(|v| v.to_string()),
                        prop::sample::select(vec!["x", "y", "z", "F", "U", "I", "ascii", "binary", "binary_compressed", "-1", "nan"]).prop_map(String::from),
                    ],
                    0..5,
                ),
            ),
            0..12,
        ),
        data in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut file = Vec::new();
        for (k, v) in &lines {
            file.extend_from_slice(format!("{k} {}\n", v.join(" ")).as_bytes());
        }
        file.extend_from_slice(&data);
        check_pcd(&file)?;
    }
}

// --- KITTI ----------------------------------------------------------------------------------------

/// Column counts around every check: too few, the usual ones, records larger than the file and
/// `4 * columns` overflowing (or wrapping to a small record).
fn columns() -> impl Strategy<Value = usize> {
    prop_oneof![
        4 => 0_usize..9,
        1 => edge_value().prop_map(|v| usize::try_from(v).unwrap_or(usize::MAX)),
        1 => (0_usize..4).prop_map(|k| usize::MAX / 4 + k),
    ]
}

proptest! {
    #![proptest_config(config())]

    /// Valid records (some NaN/inf), then the column count and the length perturbed.
    #[test]
    fn fuzz_kitti_near_misses_never_panic_or_overallocate(
        true_columns in 3_usize..7,
        points in 0_usize..40,
        columns in columns(),
        trim in 0_usize..6,
        bad in prop::collection::vec(any::<bool>(), 40),
    ) {
        let mut bytes = Vec::new();
        for (p, &nan) in bad.iter().enumerate().take(points) {
            for c in 0..true_columns {
                let v = if c == 0 && nan { f32::NAN } else { (p * 10 + c) as f32 };
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        bytes.truncate(bytes.len().saturating_sub(trim));
        let (result, peak) = alloc_meter::peak_bytes_during(|| parse_kitti(&bytes, columns));
        let bound = BYTES_PER_INPUT_BYTE * bytes.len() + SLACK_BYTES;
        prop_assert!(peak <= bound, "{} bytes held for {} input bytes", peak, bytes.len());
        if let Ok(k) = result {
            prop_assert!(columns >= 3);
            prop_assert_eq!(k.records * 4 * columns, bytes.len());
            prop_assert_eq!(k.cloud.len() + k.dropped_non_finite, k.records);
            prop_assert!(k.cloud.validate().is_ok());
            if columns == true_columns && trim == 0 {
                let nan = bad[..points].iter().filter(|b| **b).count();
                prop_assert_eq!(k.dropped_non_finite, nan);
            }
        } else {
            // The true column count of an untrimmed file always parses.
            prop_assert!(columns != true_columns || trim > 0);
        }
    }
}
