use proptest::prelude::*;

use super::*;

/// Sensor frame ids of the generated sites.
fn names() -> Vec<String> {
    vec![
        "lidar_a".to_owned(),
        "lidar_b".to_owned(),
        "lidar_c".to_owned(),
    ]
}

fn finite() -> impl Strategy<Value = f64> {
    -1.0e4..1.0e4_f64
}

fn object(with_time: bool) -> impl Strategy<Value = DiscoveredObject> {
    (
        [finite(), finite(), finite()],
        (0.0..30.0_f64, 0.0..5.0_f64, 0.0..6.0_f64),
        -1.6..1.6_f64,
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        0.0..=1.0_f64,
        (any::<u32>(), 0_u32..4, 1_u32..6),
        prop::collection::vec((0_u8..5, 0_u8..3, any::<u32>()), 0..6),
        prop::collection::vec(
            (
                (
                    any::<f32>().prop_filter("finite", |v| v.is_finite()),
                    -1.0e3..1.0e3_f32,
                    -10.0..10.0_f32,
                )
                    .prop_map(|(x, y, z)| [x, y, z]),
                -0.5..0.1_f32,
            ),
            0..40,
        ),
    )
        .prop_map(
            move |(centre, (l, w, h), yaw, cost, score, (n, ns, nf), mut sources, pts)| {
                sources.sort_unstable();
                let (points, times): (Vec<[f32; 3]>, Vec<f32>) = pts.into_iter().unzip();
                DiscoveredObject {
                    fitted: FittedBox {
                        centre,
                        length_m: l,
                        width_m: w,
                        height_m: h,
                        yaw,
                        criterion_value: cost,
                    },
                    score,
                    num_points: n,
                    num_sensors: ns,
                    num_frames: nf,
                    sources,
                    points,
                    point_time_s: if with_time { times } else { Vec::new() },
                }
            },
        )
}

fn frame() -> impl Strategy<Value = ObjectFrame> {
    (
        // Stamps a builtin_interfaces/Time holds (i32 seconds).
        -2_000_000_000_000_000_000..2_000_000_000_000_000_000_i64,
        any::<bool>().prop_flat_map(|t| prop::collection::vec(object(t), 0..5)),
    )
        .prop_map(|(stamp_ns, objects)| ObjectFrame { stamp_ns, objects })
}

proptest! {
    /// What the tracker and recorder cores read of a discovered frame survives the message
    /// bit for bit (the discovery core -> message -> next core identity).
    #[test]
    fn discovered_frame_survives_its_message(f in frame()) {
        let msg = to_discovered_msg(&f, "site", &names());
        let back = from_discovered_msg(&msg).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back.stamp_ns, f.stamp_ns);
        prop_assert_eq!(back.objects.len(), f.objects.len());
        for (a, b) in back.objects.iter().zip(&f.objects) {
            // Bit equality, so -0.0 vs 0.0 or a rounding in a quaternion would show.
            prop_assert_eq!(a.fitted.centre.map(f64::to_bits), b.fitted.centre.map(f64::to_bits));
            prop_assert_eq!(a.fitted.yaw.to_bits(), b.fitted.yaw.to_bits());
            prop_assert_eq!(a.fitted.length_m.to_bits(), b.fitted.length_m.to_bits());
            prop_assert_eq!(a.fitted.width_m.to_bits(), b.fitted.width_m.to_bits());
            prop_assert_eq!(a.fitted.height_m.to_bits(), b.fitted.height_m.to_bits());
            prop_assert_eq!(a.score.to_bits(), b.score.to_bits());
            prop_assert_eq!(a, b);
        }
    }

    /// The message survives CDR (what DDS and a bag carry) unchanged.
    #[test]
    fn discovered_message_survives_cdr(f in frame()) {
        let msg = to_discovered_msg(&f, "site", &names());
        let bytes = crate::cdr::to_cdr(&msg).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back: DiscoveredObjectArray =
            crate::cdr::from_cdr(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back, msg);
    }
}

/// A car-sized box at the origin.
fn car_box() -> FittedBox {
    FittedBox {
        centre: [0.0; 3],
        length_m: 4.0,
        width_m: 2.0,
        height_m: 1.5,
        yaw: 0.0,
        criterion_value: 0.0,
    }
}

#[test]
fn source_sensors_are_the_sorted_frame_ids_of_the_sources() {
    let f = ObjectFrame {
        stamp_ns: 5,
        objects: vec![DiscoveredObject {
            fitted: car_box(),
            score: 0.5,
            num_points: 3,
            num_sensors: 2,
            num_frames: 2,
            sources: vec![(0, 2, 1), (1, 0, 1), (1, 2, 1)],
            points: vec![[0.0; 3]; 3],
            point_time_s: Vec::new(),
        }],
    };
    let msg = to_discovered_msg(&f, "site", &names());
    assert_eq!(msg.objects[0].source_sensors, ["lidar_a", "lidar_c"]);
    assert_eq!(msg.objects[0].points.point_step, XYZ_STEP);
}

#[test]
fn rejects_an_object_cloud_with_a_foreign_layout() {
    let f = ObjectFrame {
        stamp_ns: 5,
        objects: vec![DiscoveredObject {
            fitted: car_box(),
            score: 0.5,
            num_points: 2,
            num_sensors: 1,
            num_frames: 1,
            sources: vec![(0, 0, 2)],
            points: vec![[1.0, 2.0, 3.0]; 2],
            point_time_s: vec![0.0; 2],
        }],
    };
    let good = to_discovered_msg(&f, "site", &names());
    let mut short = good.clone();
    short.objects[0].points.data.pop();
    assert!(matches!(
        from_discovered_msg(&short),
        Err(MessageError::PointLayout { object: 0, .. })
    ));
    let mut swapped = good.clone();
    swapped.objects[0].points.fields.swap(0, 1);
    assert!(matches!(
        from_discovered_msg(&swapped),
        Err(MessageError::PointLayout { .. })
    ));
    let mut nan = good;
    nan.objects[0].yaw = f64::NAN;
    assert!(matches!(
        from_discovered_msg(&nan),
        Err(MessageError::NonFinite { field: "yaw", .. })
    ));
}
