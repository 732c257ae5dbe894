//! Codec tests: driver layouts, one regression test per validation error, property tests.

use proptest::prelude::*;

use super::*;
use crate::std_msgs::Header;

fn field(name: &str, offset: u32, datatype: u8) -> PointField {
    PointField {
        name: name.to_owned(),
        offset,
        datatype,
        count: 1,
    }
}

fn sample_cloud(n: usize) -> Cloud {
    Cloud {
        xyz: (0..n)
            .map(|i| {
                [
                    i as f32 + 0.5,
                    -(i as f32) * 0.25 - 1.0,
                    0.125 * i as f32 + 2.0,
                ]
            })
            .collect(),
        intensity: (0..n).map(|i| (i * 3) as f32).collect(),
        ring: (0..n).map(|i| (i % 64) as u16).collect(),
        time_offset_ns: (0..n).map(|i| i as u32 * 48_828).collect(),
    }
}

fn ouster_msg(n: usize) -> PointCloud2 {
    encode_ouster(&sample_cloud(n), Header::default(), 1, n as u32).expect("encode")
}

#[test]
fn ouster_fields_match_driver_offsets() {
    let f = ouster_fields();
    let got: Vec<(&str, u32, u8)> = f
        .iter()
        .map(|f| (f.name.as_str(), f.offset, f.datatype))
        .collect();
    assert_eq!(
        got,
        vec![
            ("x", 0, PointField::FLOAT32),
            ("y", 4, PointField::FLOAT32),
            ("z", 8, PointField::FLOAT32),
            ("intensity", 16, PointField::FLOAT32),
            ("t", 20, PointField::UINT32),
            ("reflectivity", 24, PointField::UINT16),
            ("ring", 26, PointField::UINT16),
            ("ambient", 28, PointField::UINT16),
            ("range", 32, PointField::UINT32),
        ]
    );
}

#[test]
fn ouster_round_trip_keeps_every_channel() {
    let cloud = sample_cloud(100);
    let msg = encode_ouster(&cloud, Header::default(), 4, 25).expect("encode");
    assert_eq!(
        (msg.height, msg.width, msg.point_step, msg.row_step),
        (4, 25, 48, 25 * 48)
    );
    assert_eq!(msg.data.len(), 100 * 48);
    let (back, stats) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(back, cloud);
    assert_eq!(
        stats,
        DecodeStats {
            total_points: 100,
            kept_points: 100,
            ..DecodeStats::default()
        }
    );
}

#[test]
fn ouster_encode_writes_range_in_mm_at_offset_32() {
    let cloud = Cloud {
        xyz: vec![[3.0, 4.0, 0.0]],
        ..Cloud::default()
    };
    let msg = encode_ouster(&cloud, Header::default(), 1, 1).expect("encode");
    let range = u32::from_le_bytes(msg.data[32..36].try_into().expect("4 bytes"));
    assert_eq!(range, 5000);
}

#[test]
fn ouster_encode_falls_back_to_one_row_when_shape_does_not_fit() {
    let msg = encode_ouster(&sample_cloud(10), Header::default(), 64, 1024).expect("encode");
    assert_eq!((msg.height, msg.width, msg.row_step), (1, 10, 480));
}

#[test]
fn xyz_intensity_option_skips_ring_and_time() {
    let (c, _) = decode(&ouster_msg(10), DecodeOptions::xyz_intensity()).expect("decode");
    assert_eq!(c.len(), 10);
    assert_eq!(c.intensity.len(), 10);
    assert!(c.ring.is_empty() && c.time_offset_ns.is_empty());
}

#[test]
fn plain_xyzi_round_trips() {
    let cloud = Cloud {
        ring: vec![],
        time_offset_ns: vec![],
        ..sample_cloud(7)
    };
    let msg = encode_xyzi(&cloud, Header::default()).expect("encode");
    assert_eq!(msg.point_step, 16);
    let (back, _) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(back, cloud);
}

#[test]
fn velodyne_layout_converts_float_seconds_to_ns() {
    // velodyne_pointcloud's PointXYZIRT as the ROS 2 driver packs it: 22 bytes, time f32 seconds @18.
    let fields = vec![
        field("x", 0, PointField::FLOAT32),
        field("y", 4, PointField::FLOAT32),
        field("z", 8, PointField::FLOAT32),
        field("intensity", 12, PointField::FLOAT32),
        field("ring", 16, PointField::UINT16),
        field("time", 18, PointField::FLOAT32),
    ];
    let mut data = Vec::new();
    for (i, t_s) in [0.0_f32, 0.000_05, 0.099_9].into_iter().enumerate() {
        for v in [1.0_f32 + i as f32, 2.0, 3.0, 10.0 * i as f32] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&(i as u16 * 5).to_le_bytes());
        data.extend_from_slice(&t_s.to_le_bytes());
    }
    let msg = PointCloud2 {
        height: 1,
        width: 3,
        fields,
        point_step: 22,
        row_step: 66,
        data,
        ..PointCloud2::default()
    };
    let (c, _) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(
        c.xyz,
        vec![[1.0, 2.0, 3.0], [2.0, 2.0, 3.0], [3.0, 2.0, 3.0]]
    );
    assert_eq!(c.intensity, vec![0.0, 10.0, 20.0]);
    assert_eq!(c.ring, vec![0, 5, 10]);
    // f32 seconds carry ~7 significant digits; allow 10 ns.
    for (got, want) in c.time_offset_ns.iter().zip([0_i64, 50_000, 99_900_000]) {
        assert!((i64::from(*got) - want).abs() <= 10, "{got} vs {want}");
    }
}

#[test]
fn negative_float_time_saturates_to_zero_and_is_counted() {
    let fields = vec![
        field("x", 0, PointField::FLOAT32),
        field("y", 4, PointField::FLOAT32),
        field("z", 8, PointField::FLOAT32),
        field("time", 12, PointField::FLOAT64),
    ];
    let mut data = Vec::new();
    for v in [1.0_f32, 1.0, 1.0] {
        data.extend_from_slice(&v.to_le_bytes());
    }
    data.extend_from_slice(&(-0.01_f64).to_le_bytes());
    let msg = PointCloud2 {
        height: 1,
        width: 1,
        fields,
        point_step: 20,
        row_step: 20,
        data,
        ..Default::default()
    };
    let (c, stats) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(c.time_offset_ns, vec![0]);
    assert_eq!(stats.time_saturated, 1);
}

#[test]
fn drops_and_counts_nan_and_all_zero_points() {
    let mut cloud = sample_cloud(6);
    cloud.xyz[1] = [f32::NAN, 1.0, 1.0];
    cloud.xyz[2] = [0.0, 0.0, 0.0];
    cloud.xyz[4] = [1.0, f32::INFINITY, 1.0];
    let msg = encode_ouster(&cloud, Header::default(), 2, 3).expect("encode");
    assert!(!msg.is_dense);
    for options in [DecodeOptions::default(), DecodeOptions::xyz_intensity()] {
        let (c, stats) = decode(&msg, options).expect("decode");
        assert_eq!(stats.total_points, 6);
        assert_eq!(stats.dropped_non_finite, 2);
        assert_eq!(stats.dropped_zero, 1);
        assert_eq!(stats.kept_points, 3);
        assert_eq!(c.xyz, vec![cloud.xyz[0], cloud.xyz[3], cloud.xyz[5]]);
        assert_eq!(
            c.intensity,
            vec![cloud.intensity[0], cloud.intensity[3], cloud.intensity[5]]
        );
    }
}

#[test]
fn organised_cloud_with_row_padding_decodes_every_row() {
    let cloud = sample_cloud(12);
    let mut msg = encode_ouster(&cloud, Header::default(), 3, 4).expect("encode");
    msg = pad_rows(msg, 7);
    assert_eq!(msg.row_step, 4 * 48 + 7);
    let (back, _) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(back, cloud);
}

#[test]
fn integer_xyz_and_intensity_are_converted() {
    let fields = vec![
        field("z", 0, PointField::INT16),
        field("x", 2, PointField::INT8),
        field("y", 3, PointField::UINT32),
        field("intensity", 7, PointField::UINT8),
    ];
    let mut data = Vec::new();
    data.extend_from_slice(&(-3_i16).to_le_bytes());
    data.push((-2_i8) as u8);
    data.extend_from_slice(&70_000_u32.to_le_bytes());
    data.push(200);
    let msg = PointCloud2 {
        height: 1,
        width: 1,
        fields,
        point_step: 8,
        row_step: 8,
        data,
        ..Default::default()
    };
    let (c, _) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert_eq!(c.xyz, vec![[-2.0, 70_000.0, -3.0]]);
    assert_eq!(c.intensity, vec![200.0]);
}

#[test]
fn empty_cloud_decodes_to_empty() {
    let msg = encode_ouster(&Cloud::default(), Header::default(), 0, 0).expect("encode");
    let (c, stats) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert!(c.is_empty());
    assert_eq!(stats.total_points, 0);
}

// --- one regression test per validation error -------------------------------------------------------

#[test]
fn rejects_zero_point_step() {
    let mut msg = ouster_msg(4);
    msg.point_step = 0;
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::ZeroPointStep)
    );
}

#[test]
fn rejects_field_past_point_step() {
    let mut msg = ouster_msg(4);
    msg.point_step = 35; // range u32 @32 needs 36
    let err = decode(&msg, DecodeOptions::default()).expect_err("must fail");
    assert_eq!(
        err,
        DecodeError::FieldPastPointStep {
            name: "range".into(),
            offset: 32,
            size_bytes: 4,
            point_step: 35
        }
    );
    assert!(err.to_string().contains("range"));
}

#[test]
fn rejects_data_length_mismatch() {
    let mut msg = ouster_msg(4);
    msg.data.pop();
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::DataLengthMismatch {
            len: 4 * 48 - 1,
            expected: 4 * 48
        })
    );
}

#[test]
fn rejects_row_step_smaller_than_width_times_point_step() {
    let mut msg = ouster_msg(4);
    msg.row_step = 4 * 48 - 1;
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::RowStepTooSmall {
            row_step: 191,
            width: 4,
            point_step: 48
        })
    );
}

#[test]
fn rejects_unknown_datatype() {
    let mut msg = ouster_msg(4);
    msg.fields[7].datatype = 9;
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::UnknownDatatype {
            name: "ambient".into(),
            datatype: 9
        })
    );
}

#[test]
fn rejects_big_endian() {
    let mut msg = ouster_msg(4);
    msg.is_bigendian = true;
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::UnsupportedBigEndian)
    );
    assert_eq!(
        Decoder::default().decode(&msg),
        Err(DecodeError::UnsupportedBigEndian)
    );
}

#[test]
fn rejects_xyz_count_other_than_one() {
    let mut msg = ouster_msg(4);
    msg.fields[1].count = 2;
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::BadCount {
            name: "y".into(),
            count: 2
        })
    );
}

#[test]
fn rejects_missing_z() {
    let mut msg = ouster_msg(4);
    msg.fields.retain(|f| f.name != "z");
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::MissingField { name: "z" })
    );
}

#[test]
fn rejects_duplicate_field() {
    let mut msg = ouster_msg(4);
    msg.fields[3].name = "x".into();
    assert_eq!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::DuplicateField { name: "x".into() })
    );
}

#[test]
fn rejects_huge_row_step_times_height_without_overflow() {
    let mut msg = ouster_msg(4);
    msg.row_step = u32::MAX;
    msg.height = u32::MAX;
    assert!(matches!(
        decode(&msg, DecodeOptions::default()),
        Err(DecodeError::DataLengthMismatch { .. })
    ));
}

#[test]
fn zero_width_with_huge_height_decodes_without_walking_empty_rows() {
    // Found by pointcloud2_fuzz: width 0, row_step 0, height u32::MAX passes the geometry checks
    // with no data, and the decoder used to loop over 4 billion empty rows.
    let mut msg = encode_xyzi(&Cloud::default(), Header::default()).expect("encode");
    msg.width = 0;
    msg.row_step = 0;
    msg.height = u32::MAX;
    let start = std::time::Instant::now();
    let (cloud, stats) = decode(&msg, DecodeOptions::default()).expect("decode");
    assert!(cloud.is_empty());
    assert_eq!(stats.total_points, 0);
    assert!(start.elapsed() < std::time::Duration::from_secs(1));
}

#[test]
fn cached_decoder_names_the_same_problem_as_decode() {
    // Found by pointcloud2_fuzz: point_step 0 and big-endian gave ZeroPointStep from `decode` but
    // UnsupportedBigEndian from `Decoder`.
    let mut msg = encode_xyzi(&sample_cloud(3), Header::default()).expect("encode");
    msg.point_step = 0;
    msg.is_bigendian = true;
    assert_eq!(
        Decoder::default().decode(&msg),
        decode(&msg, DecodeOptions::default())
    );
    // A cache hit still refuses big-endian data.
    let mut d = Decoder::default();
    let mut msg = encode_xyzi(&sample_cloud(3), Header::default()).expect("encode");
    assert!(d.decode(&msg).is_ok());
    msg.is_bigendian = true;
    assert_eq!(d.decode(&msg), Err(DecodeError::UnsupportedBigEndian));
}

#[test]
fn decoder_reuses_layout_and_notices_changed_fields() {
    let mut dec = Decoder::new(DecodeOptions::default());
    let a = ouster_msg(5);
    let (c1, _) = dec.decode(&a).expect("decode");
    let (c2, _) = dec.decode(&a).expect("decode");
    assert_eq!(c1, c2);
    let cloud = Cloud {
        ring: vec![],
        time_offset_ns: vec![],
        ..sample_cloud(3)
    };
    let b = encode_xyzi(&cloud, Header::default()).expect("encode");
    let (c3, _) = dec.decode(&b).expect("decode");
    assert_eq!(c3, cloud);
    let mut bad = b.clone();
    bad.point_step = 0;
    assert_eq!(dec.decode(&bad), Err(DecodeError::ZeroPointStep));
}

#[test]
fn encode_rejects_inconsistent_channels_and_shape() {
    let mut cloud = sample_cloud(4);
    cloud.ring.pop();
    assert!(matches!(
        encode_ouster(&cloud, Header::default(), 1, 4),
        Err(EncodeError::Channels(_))
    ));
    let cloud = sample_cloud(4);
    let fields = ouster_fields();
    assert_eq!(
        encode_with_fields(&cloud, Header::default(), fields, 48, 2, 3),
        Err(EncodeError::Shape {
            height: 2,
            width: 3,
            points: 4
        })
    );
}

// --- property tests -----------------------------------------------------------------------------------

/// Appends `pad` zero bytes to every row.
fn pad_rows(mut msg: PointCloud2, pad: usize) -> PointCloud2 {
    let row = msg.row_step as usize;
    let mut data = Vec::with_capacity(msg.data.len() + pad * msg.height as usize);
    for r in 0..msg.height as usize {
        data.extend_from_slice(&msg.data[r * row..(r + 1) * row]);
        data.extend(std::iter::repeat_n(0xA5_u8, pad));
    }
    msg.data = data;
    msg.row_step += pad as u32;
    msg
}

/// A random valid layout: which channels, their datatypes, field order and padding.
#[derive(Debug, Clone)]
struct LayoutSpec {
    xyz: [Scalar; 3],
    intensity: Option<Scalar>,
    ring: Option<Scalar>,
    /// `Some((name, datatype))`.
    time: Option<(&'static str, Scalar)>,
    extra: Vec<Scalar>,
    order_seed: Vec<u8>,
    gaps: Vec<u8>,
    tail_pad: u8,
}

impl LayoutSpec {
    /// Fields and point step.
    fn fields(&self) -> (Vec<PointField>, u32) {
        let mut items: Vec<(String, Scalar)> = vec![
            ("x".into(), self.xyz[0]),
            ("y".into(), self.xyz[1]),
            ("z".into(), self.xyz[2]),
        ];
        if let Some(s) = self.intensity {
            items.push(("intensity".into(), s));
        }
        if let Some(s) = self.ring {
            items.push(("ring".into(), s));
        }
        if let Some((n, s)) = self.time {
            items.push((n.into(), s));
        }
        for (i, s) in self.extra.iter().enumerate() {
            items.push((format!("extra{i}"), *s));
        }
        // Deterministic shuffle by the seed.
        let mut keyed: Vec<(u8, usize, (String, Scalar))> = items
            .into_iter()
            .enumerate()
            .map(|(i, it)| (self.order_seed.get(i).copied().unwrap_or(0), i, it))
            .collect();
        keyed.sort_by_key(|(k, i, _)| (*k, *i));
        let mut off = 0_u32;
        let mut fields = Vec::new();
        for (j, (_, _, (name, s))) in keyed.into_iter().enumerate() {
            off += u32::from(self.gaps.get(j).copied().unwrap_or(0));
            fields.push(PointField {
                name,
                offset: off,
                datatype: s.datatype(),
                count: 1,
            });
            off += s.size_bytes() as u32;
        }
        (fields, off + u32::from(self.tail_pad))
    }
}

fn scalar() -> impl Strategy<Value = Scalar> {
    prop::sample::select(Scalar::ALL.to_vec())
}

fn layout_spec() -> impl Strategy<Value = LayoutSpec> {
    let xyz_t = prop::sample::select(vec![Scalar::F32, Scalar::F64]);
    (
        [xyz_t.clone(), xyz_t.clone(), xyz_t],
        prop::option::of(prop::sample::select(vec![
            Scalar::F32,
            Scalar::F64,
            Scalar::U8,
            Scalar::U16,
            Scalar::I16,
            Scalar::U32,
        ])),
        prop::option::of(prop::sample::select(vec![
            Scalar::U8,
            Scalar::U16,
            Scalar::U32,
            Scalar::I32,
            Scalar::F32,
        ])),
        prop::option::of(prop::sample::select(vec![
            ("t", Scalar::U32),
            ("time", Scalar::F64),
            ("offset_time", Scalar::U32),
        ])),
        prop::collection::vec(scalar(), 0..3),
        prop::collection::vec(any::<u8>(), 9),
        prop::collection::vec(0_u8..6, 9),
        0_u8..9,
    )
        .prop_map(
            |(xyz, intensity, ring, time, extra, order_seed, gaps, tail_pad)| LayoutSpec {
                xyz,
                intensity,
                ring,
                time,
                extra,
                order_seed,
                gaps,
                tail_pad,
            },
        )
}

/// Largest value a channel of datatype `s` can hold exactly, capped at `cap`.
fn max_of(s: Scalar, cap: f64) -> f64 {
    match s {
        Scalar::U8 => 255.0,
        Scalar::I16 => 32_767.0,
        Scalar::U16 => 65_535.0,
        _ => cap,
    }
}

/// A spec, shape and a cloud whose values every chosen datatype holds exactly.
fn valid_case() -> impl Strategy<Value = (LayoutSpec, u32, u32, Cloud, usize)> {
    (layout_spec(), 1_u32..4, 0_u32..12, 0_usize..10).prop_flat_map(|(spec, h, w, pad)| {
        let n = (h * w) as usize;
        let imax = spec.intensity.map_or(1.0, |s| max_of(s, 1.0e6));
        let rmax = spec.ring.map_or(1.0, |s| max_of(s, 65_535.0)) as u16;
        let coord = prop_oneof![-200.0_f32..-0.001, 0.001_f32..200.0];
        (
            prop::collection::vec([coord.clone(), coord.clone(), coord], n),
            prop::collection::vec(0_u32..=(imax as u32), n),
            prop::collection::vec(0_u16..=rmax, n),
            prop::collection::vec(any::<u32>(), n),
        )
            .prop_map(move |(xyz, inten, ring, time)| {
                let cloud = Cloud {
                    xyz,
                    intensity: if spec.intensity.is_some() {
                        inten.iter().map(|v| *v as f32).collect()
                    } else {
                        vec![]
                    },
                    ring: if spec.ring.is_some() { ring } else { vec![] },
                    time_offset_ns: if spec.time.is_some() { time } else { vec![] },
                };
                (spec.clone(), h, w, cloud, pad)
            })
    })
}

/// Ways to break a valid message, each with the error it must produce.
#[derive(Debug, Clone, Copy)]
enum Breakage {
    ZeroPointStep,
    ShrinkPointStep,
    DataLength(i8),
    UnknownDatatype(usize, u8),
    BigEndian,
    RowStepTooSmall,
    CoordCount(usize),
    DropCoord(usize),
}

fn breakage() -> impl Strategy<Value = Breakage> {
    prop_oneof![
        Just(Breakage::ZeroPointStep),
        Just(Breakage::ShrinkPointStep),
        prop_oneof![-20_i8..0, 1_i8..20].prop_map(Breakage::DataLength),
        (0_usize..16, prop_oneof![Just(0_u8), 9_u8..=255])
            .prop_map(|(i, d)| Breakage::UnknownDatatype(i, d)),
        Just(Breakage::BigEndian),
        Just(Breakage::RowStepTooSmall),
        (0_usize..3).prop_map(Breakage::CoordCount),
        (0_usize..3).prop_map(Breakage::DropCoord),
    ]
}

/// Decodes with the generic per-datatype path only (the oracle for the fast paths).
fn decode_generic_only(msg: &PointCloud2, options: DecodeOptions) -> (Cloud, DecodeStats) {
    let layout =
        CloudLayout::resolve(&msg.fields, msg.point_step, msg.is_bigendian).expect("layout");
    let n = (msg.width * msg.height) as usize;
    let mut cloud = Cloud::default();
    let mut stats = DecodeStats {
        total_points: n,
        ..DecodeStats::default()
    };
    let keep = |s: Option<FieldSlot>, on: bool| s.filter(|_| on);
    for r in 0..msg.height as usize {
        let start = r * msg.row_step as usize;
        let row = &msg.data[start..start + msg.width as usize * layout.point_step];
        decode_row_generic(
            row,
            &layout,
            keep(layout.intensity, options.intensity),
            keep(layout.ring, options.ring),
            keep(layout.time, options.time),
            &mut cloud,
            &mut stats,
        );
    }
    stats.kept_points = cloud.len();
    (cloud, stats)
}

/// A point that is sometimes NaN, infinite or an all-zero no-return.
fn lidar_point() -> impl Strategy<Value = [f32; 3]> {
    prop_oneof![
        6 => [-150.0_f32..150.0, -150.0_f32..150.0, -20.0_f32..20.0],
        1 => Just([0.0, 0.0, 0.0]),
        1 => Just([f32::NAN, 0.0, 1.0]),
        1 => Just([1.0, f32::NEG_INFINITY, 1.0]),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_valid_layouts_round_trip((spec, h, w, cloud, pad) in valid_case()) {
        let (fields, step) = spec.fields();
        let msg = encode_with_fields(&cloud, Header::default(), fields, step, h, w).expect("encode");
        let msg = pad_rows(msg, pad);
        let (back, stats) = decode(&msg, DecodeOptions::default()).expect("decode");
        prop_assert_eq!(stats.kept_points, cloud.len());
        prop_assert_eq!(stats.dropped_non_finite + stats.dropped_zero + stats.time_saturated, 0);
        prop_assert_eq!(&back, &cloud);
        // The cached decoder agrees with the one-shot decode.
        let (again, _) = Decoder::default().decode(&msg).expect("decode");
        prop_assert_eq!(&again, &cloud);
    }

    #[test]
    fn fast_paths_agree_with_the_generic_path(
        xyz in prop::collection::vec(lidar_point(), 0..300),
        seed in any::<u32>(),
        options in (any::<bool>(), any::<bool>(), any::<bool>())
            .prop_map(|(intensity, ring, time)| DecodeOptions { intensity, ring, time }),
        drop_channels in any::<bool>(),
    ) {
        let n = xyz.len();
        let s = seed as usize;
        let mut cloud = Cloud {
            xyz,
            intensity: (0..n).map(|i| ((i * 31 + s) % 4096) as f32 * 0.5).collect(),
            ring: (0..n).map(|i| ((i + s) % 128) as u16).collect(),
            time_offset_ns: (0..n).map(|i| (i as u32).wrapping_mul(seed | 1)).collect(),
        };
        if drop_channels {
            cloud.ring.clear();
        }
        let msg = encode_ouster(&cloud, Header::default(), 1, n as u32).expect("encode");
        let fast = decode(&msg, options).expect("decode");
        prop_assert_eq!(&fast, &decode_generic_only(&msg, options));
        let plain = encode_xyzi(&Cloud { ring: vec![], time_offset_ns: vec![], ..cloud }, Header::default())
            .expect("encode");
        prop_assert_eq!(decode(&plain, options).expect("decode"), decode_generic_only(&plain, options));
    }

    #[test]
    fn near_miss_layouts_error_with_the_named_problem(
        (spec, h, w, cloud, _pad) in valid_case(),
        brk in breakage(),
    ) {
        let (fields, step) = spec.fields();
        let mut msg = encode_with_fields(&cloud, Header::default(), fields, step, h, w).expect("encode");
        let result = match brk {
            Breakage::ZeroPointStep => {
                msg.point_step = 0;
                prop_assert_eq!(decode(&msg, DecodeOptions::default()), Err(DecodeError::ZeroPointStep));
                return Ok(());
            }
            Breakage::ShrinkPointStep => {
                let end = msg.fields.iter().map(|f| f.offset + Scalar::from_datatype(f.datatype).map_or(1, |s| s.size_bytes() as u32)).max().unwrap_or(1);
                msg.point_step = end - 1;
                decode(&msg, DecodeOptions::default())
            }
            Breakage::DataLength(d) => {
                if d < 0 {
                    let k = (d.unsigned_abs() as usize).min(msg.data.len());
                    prop_assume!(k > 0);
                    msg.data.truncate(msg.data.len() - k);
                } else {
                    msg.data.extend(std::iter::repeat_n(0_u8, d as usize));
                }
                decode(&msg, DecodeOptions::default())
            }
            Breakage::UnknownDatatype(i, d) => {
                let i = i % msg.fields.len();
                msg.fields[i].datatype = d;
                prop_assert_eq!(
                    decode(&msg, DecodeOptions::default()),
                    Err(DecodeError::UnknownDatatype { name: msg.fields[i].name.clone(), datatype: d })
                );
                return Ok(());
            }
            Breakage::BigEndian => {
                msg.is_bigendian = true;
                decode(&msg, DecodeOptions::default())
            }
            Breakage::RowStepTooSmall => {
                prop_assume!(msg.width > 0);
                msg.row_step -= 1;
                decode(&msg, DecodeOptions::default())
            }
            Breakage::CoordCount(i) => {
                msg.fields.iter_mut().find(|f| f.name == ["x", "y", "z"][i]).expect("coord").count = 2;
                decode(&msg, DecodeOptions::default())
            }
            Breakage::DropCoord(i) => {
                msg.fields.retain(|f| f.name != ["x", "y", "z"][i]);
                prop_assert_eq!(decode(&msg, DecodeOptions::default()), Err(DecodeError::MissingField { name: ["x", "y", "z"][i] }));
                return Ok(());
            }
        };
        let err = result.expect_err("broken message must not decode");
        let ok = match brk {
            Breakage::ShrinkPointStep => matches!(err, DecodeError::FieldPastPointStep { .. }),
            Breakage::DataLength(_) => matches!(err, DecodeError::DataLengthMismatch { .. }),
            Breakage::BigEndian => err == DecodeError::UnsupportedBigEndian,
            Breakage::RowStepTooSmall => matches!(err, DecodeError::RowStepTooSmall { .. }),
            // Doubling a coordinate can also push it past the point's end; either names the field.
            Breakage::CoordCount(_) => matches!(err, DecodeError::BadCount { .. } | DecodeError::FieldPastPointStep { .. }),
            _ => false,
        };
        prop_assert!(ok, "{:?} gave {:?}", brk, err);
    }

    #[test]
    fn arbitrary_messages_never_panic(
        fields in prop::collection::vec(
            (prop::sample::select(vec!["x", "y", "z", "intensity", "ring", "t", "time", "q"]), 0_u32..40, 0_u8..10, 0_u32..3),
            0..8,
        ),
        point_step in 0_u32..48,
        height in 0_u32..4,
        width in 0_u32..6,
        row_extra in 0_u32..8,
        data_len in 0_usize..600,
        big in any::<bool>(),
    ) {
        let msg = PointCloud2 {
            header: Header::default(),
            height,
            width,
            fields: fields.into_iter().map(|(n, o, d, c)| PointField { name: n.into(), offset: o, datatype: d, count: c }).collect(),
            is_bigendian: big,
            point_step,
            row_step: width * point_step + row_extra,
            data: (0..data_len).map(|i| (i * 37 % 251) as u8).collect(),
            is_dense: false,
        };
        if let Ok((c, stats)) = decode(&msg, DecodeOptions::default()) {
            prop_assert!(c.validate().is_ok());
            prop_assert_eq!(stats.kept_points + stats.dropped_non_finite + stats.dropped_zero, stats.total_points);
        }
    }
}
