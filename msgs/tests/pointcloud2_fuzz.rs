//! Fuzz tests of the PointCloud2 layout decoder: near-miss messages (a valid encoded cloud with
//! one header value, field or a few data bytes changed) must never panic, must keep every count
//! true and must never allocate more than a bound proportional to the message size.
//!
//! Run alone: `cargo test -p rsu_msgs --test pointcloud2_fuzz` (add `--release` for speed); more
//! cases with `PROPTEST_CASES=5000`. Failing cases are kept in `tests/pointcloud2_fuzz.txt`.

#[path = "../../perception/tests/alloc_meter/mod.rs"]
mod alloc_meter;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use rsu_msgs::pointcloud2::Cloud;
use rsu_msgs::pointcloud2::{
    CloudLayout, DecodeOptions, Decoder, Scalar, decode, decode_with_layout, encode_with_fields,
};
use rsu_msgs::sensor_msgs::{PointCloud2, PointField};
use rsu_msgs::std_msgs::Header;

#[global_allocator]
static METER: alloc_meter::Meter = alloc_meter::Meter;

/// Cases per property unless `PROPTEST_CASES` says otherwise.
const DEFAULT_CASES: u32 = 256;
/// Fixed allowance for small bookkeeping allocations, bytes.
const SLACK_BYTES: usize = 64 * 1024;
/// Heap allowed per message byte: a point of one byte (overlapping 1-byte x, y, z) decodes to at
/// most 22 bytes of cloud.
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

/// u32 values on the edges of the geometry checks.
fn edge_u32() -> impl Strategy<Value = u32> {
    prop_oneof![
        prop::sample::select(vec![
            0,
            1,
            2,
            3,
            4,
            7,
            8,
            12,
            16,
            255,
            256,
            65_535,
            65_536,
            (1 << 31) - 1,
            1 << 31,
            u32::MAX - 1,
            u32::MAX,
        ]),
        any::<u32>(),
    ]
}

/// A valid message: x, y, z (f32 or f64) plus optional intensity / ring / t and a padding field,
/// in random order with random gaps, organised or not, with some NaN and all-zero points.
fn valid_msg() -> impl Strategy<Value = PointCloud2> {
    let coord = prop::sample::select(vec![Scalar::F32, Scalar::F64]);
    (
        [coord.clone(), coord.clone(), coord],
        prop::option::of(prop::sample::select(vec![
            Scalar::F32,
            Scalar::U16,
            Scalar::U8,
        ])),
        prop::option::of(prop::sample::select(vec![Scalar::U16, Scalar::U8])),
        prop::option::of(prop::sample::select(vec![Scalar::U32, Scalar::F64])),
        prop::collection::vec(any::<u8>(), 6),
        prop::collection::vec(0_u32..5, 6),
        1_u32..4,
        0_u32..8,
    )
        .prop_flat_map(|(xyz, intensity, ring, time, order, gaps, h, w)| {
            let n = (h * w) as usize;
            let point = prop_oneof![
                6 => [-100.0_f32..100.0, -100.0_f32..100.0, -10.0_f32..10.0],
                1 => Just([0.0, 0.0, 0.0]),
                1 => Just([f32::NAN, 1.0, 1.0]),
                1 => Just([1.0, f32::INFINITY, 1.0]),
            ];
            prop::collection::vec(point, n).prop_map(move |pts| {
                let mut items: Vec<(&str, Scalar)> =
                    vec![("x", xyz[0]), ("y", xyz[1]), ("z", xyz[2])];
                items.extend(intensity.map(|s| ("intensity", s)));
                items.extend(ring.map(|s| ("ring", s)));
                items.extend(time.map(|s| ("t", s)));
                items.push(("pad", Scalar::U8));
                let mut keyed: Vec<(u8, (&str, Scalar))> =
                    order.iter().copied().zip(items).collect();
                keyed.sort_by_key(|(k, (name, _))| (*k, *name));
                let mut off = 0;
                let mut fields = Vec::new();
                for (j, (_, (name, s))) in keyed.into_iter().enumerate() {
                    off += gaps[j];
                    fields.push(PointField {
                        name: name.into(),
                        offset: off,
                        datatype: s.datatype(),
                        count: 1,
                    });
                    off += s.size_bytes() as u32;
                }
                let k = pts.len();
                let cloud = Cloud {
                    xyz: pts,
                    intensity: if intensity.is_some() {
                        (0..k).map(|i| (i % 200) as f32).collect()
                    } else {
                        vec![]
                    },
                    ring: if ring.is_some() {
                        (0..k).map(|i| (i % 64) as u16).collect()
                    } else {
                        vec![]
                    },
                    time_offset_ns: if time.is_some() {
                        (0..k).map(|i| i as u32 * 1000).collect()
                    } else {
                        vec![]
                    },
                };
                encode_with_fields(&cloud, Header::default(), fields, off, h, w)
                    .unwrap_or_else(|e| panic!("the generator builds valid messages: {e}"))
            })
        })
}

/// One way to turn a valid message into a near miss.
#[derive(Debug, Clone)]
enum Pc2Mutation {
    PointStep(u32),
    RowStep(u32),
    Width(u32),
    Height(u32),
    /// Width and height both set (their product may pass the row_step check or overflow).
    Shape(u32, u32),
    FieldOffset(usize, u32),
    FieldCount(usize, u32),
    FieldDatatype(usize, u8),
    FieldName(usize, &'static str),
    BigEndian,
    /// Data shortened (negative) or lengthened by this many bytes.
    DataLength(i16),
    /// Bytes set from a fraction (per 1024) of the data.
    Bytes(u16, usize, u8),
}

fn pc2_mutation() -> impl Strategy<Value = Pc2Mutation> {
    prop_oneof![
        edge_u32().prop_map(Pc2Mutation::PointStep),
        edge_u32().prop_map(Pc2Mutation::RowStep),
        edge_u32().prop_map(Pc2Mutation::Width),
        edge_u32().prop_map(Pc2Mutation::Height),
        (edge_u32(), edge_u32()).prop_map(|(w, h)| Pc2Mutation::Shape(w, h)),
        (0_usize..8, edge_u32()).prop_map(|(i, v)| Pc2Mutation::FieldOffset(i, v)),
        (0_usize..8, edge_u32()).prop_map(|(i, v)| Pc2Mutation::FieldCount(i, v)),
        (0_usize..8, any::<u8>()).prop_map(|(i, v)| Pc2Mutation::FieldDatatype(i, v)),
        (
            0_usize..8,
            prop::sample::select(vec!["x", "y", "z", "ring", "t", "time", "intensity", "q"])
        )
            .prop_map(|(i, n)| Pc2Mutation::FieldName(i, n)),
        Just(Pc2Mutation::BigEndian),
        (-40_i16..40).prop_map(Pc2Mutation::DataLength),
        (0_u16..1024, 1_usize..5, any::<u8>()).prop_map(|(a, c, v)| Pc2Mutation::Bytes(a, c, v)),
    ]
}

fn apply(mut msg: PointCloud2, m: &Pc2Mutation) -> PointCloud2 {
    let nf = msg.fields.len().max(1);
    match *m {
        Pc2Mutation::PointStep(v) => msg.point_step = v,
        Pc2Mutation::RowStep(v) => msg.row_step = v,
        Pc2Mutation::Width(v) => msg.width = v,
        Pc2Mutation::Height(v) => msg.height = v,
        Pc2Mutation::Shape(w, h) => (msg.width, msg.height) = (w, h),
        Pc2Mutation::FieldOffset(i, v) => msg.fields[i % nf].offset = v,
        Pc2Mutation::FieldCount(i, v) => msg.fields[i % nf].count = v,
        Pc2Mutation::FieldDatatype(i, v) => msg.fields[i % nf].datatype = v,
        Pc2Mutation::FieldName(i, n) => msg.fields[i % nf].name = n.into(),
        Pc2Mutation::BigEndian => msg.is_bigendian = true,
        Pc2Mutation::DataLength(d) => {
            if d < 0 {
                let k = usize::from(d.unsigned_abs()).min(msg.data.len());
                msg.data.truncate(msg.data.len() - k);
            } else {
                msg.data.extend(std::iter::repeat_n(0x7F_u8, d as usize));
            }
        }
        Pc2Mutation::Bytes(at, count, v) => {
            let start = msg.data.len() * usize::from(at) / 1024;
            let end = (start + count).min(msg.data.len());
            msg.data[start..end].iter_mut().for_each(|b| *b = v);
        }
    }
    msg
}

fn input_bytes(msg: &PointCloud2) -> usize {
    msg.data.len() + msg.fields.iter().map(|f| f.name.len() + 16).sum::<usize>()
}

/// Decodes one-shot, through a fresh cached decoder and with the original message's layout (a
/// possibly stale one), checking the bound and the counts of every outcome.
fn check(msg: &PointCloud2, stale: Option<&CloudLayout>) -> Result<(), TestCaseError> {
    let bound = BYTES_PER_INPUT_BYTE * input_bytes(msg) + SLACK_BYTES;
    let (results, peak) = alloc_meter::peak_bytes_during(|| {
        let mut decoder = Decoder::default();
        let mut out = vec![
            decode(msg, DecodeOptions::default()),
            decoder.decode(msg),
            decoder.decode(msg),
        ];
        if let Some(layout) = stale {
            out.push(decode_with_layout(msg, layout, DecodeOptions::default()));
        }
        out
    });
    prop_assert!(
        peak <= bound,
        "{} bytes held for a {}-byte message",
        peak,
        input_bytes(msg)
    );
    // Debug text compares NaN channel values (mutated bytes) as equal, unlike `==`.
    let text: Vec<String> = results[..3].iter().map(|r| format!("{r:?}")).collect();
    prop_assert_eq!(&text[0], &text[1], "the cached decoder agrees with decode");
    prop_assert_eq!(&text[1], &text[2], "a cache hit agrees with a miss");
    for (cloud, stats) in results.iter().flatten() {
        prop_assert!(cloud.validate().is_ok());
        prop_assert_eq!(
            stats.total_points as u64,
            u64::from(msg.width) * u64::from(msg.height)
        );
        prop_assert_eq!(stats.kept_points, cloud.len());
        prop_assert_eq!(
            stats.kept_points + stats.dropped_non_finite + stats.dropped_zero,
            stats.total_points
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    /// The starting points decode, with NaN and all-zero points counted.
    #[test]
    fn fuzz_pointcloud2_valid_messages_decode_with_true_counts(msg in valid_msg()) {
        let (_, stats) = decode(&msg, DecodeOptions::default())
            .map_err(|e| TestCaseError::fail(format!("{e}")))?;
        prop_assert_eq!(stats.total_points, (msg.width * msg.height) as usize);
        check(&msg, None)?;
    }

    /// One header value, field or a few data bytes changed.
    #[test]
    fn fuzz_pointcloud2_near_misses_never_panic_or_overallocate(
        msg in valid_msg(),
        m in prop::collection::vec(pc2_mutation(), 1..3),
    ) {
        let layout = CloudLayout::resolve(&msg.fields, msg.point_step, msg.is_bigendian)
            .map_err(|e| TestCaseError::fail(format!("{e}")))?;
        let broken = m.iter().fold(msg, apply);
        check(&broken, Some(&layout))?;
    }
}
