//! Unit tests of offline and online refinement on synthetic tracklets.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::boxfit::FittedBox;
use crate::geom::iou::RotatedBox;
use crate::track::{
    Detection, TrackOutput, Tracker, TrackerParams, Tracklet, TrackletEntry, wrap_half_pi, wrap_pi,
};

/// Seed of the synthetic point noise.
const NOISE_SEED: u64 = 7;
/// 10 Hz.
const FRAME_NS: i64 = 100_000_000;

/// A 4.5 x 1.8 x 1.5 m car at `(x, y, yaw)`: its four sides (every 10 cm, 4 rows) and roof, with
/// 1 cm noise; its detection box is off by `box_offset_m` along x (a partial-view bias).
fn car(rng: &mut ChaCha8Rng, x: f64, y: f64, yaw: f64, box_offset_m: f64) -> DiscoveredObject {
    let mut local = Vec::new();
    let mut n = || rng.gen_range(-0.01..0.01);
    for i in 0..=45 {
        for k in 0..4 {
            let z = 0.3 + 0.3 * k as f64;
            local.push([-2.25 + 0.1 * i as f64, -0.9 + n(), z]);
            local.push([-2.25 + 0.1 * i as f64, 0.9 + n(), z]);
        }
    }
    for j in 0..=18 {
        for k in 0..4 {
            let z = 0.3 + 0.3 * k as f64;
            local.push([2.25 + n(), -0.9 + 0.1 * j as f64, z]);
            local.push([-2.25 + n(), -0.9 + 0.1 * j as f64, z]);
        }
    }
    for i in 0..20 {
        local.push([-1.0 + 0.1 * i as f64, 0.0, 1.5]);
    }
    object_of(&local, x, y, yaw, box_offset_m)
}

/// A car shaped as cars are, facing +x in its frame at `(x, y, yaw)`: a bonnet 0.9 m high over
/// its front 1.4 m, the cabin 1.5 m high over the next 2.3 m, the boot 1.0 m high over the last
/// 0.8 m; its near side (y = -0.9) every 10 cm in rows 0.3 m apart up to the top, and the top
/// across its width, with 1 cm noise.
fn shaped_car(rng: &mut ChaCha8Rng, x: f64, y: f64, yaw: f64) -> DiscoveredObject {
    let mut local = Vec::new();
    let mut n = || rng.gen_range(-0.01..0.01);
    for i in 0..=45 {
        let s = -2.25 + 0.1 * i as f64;
        let top = if s > 0.85 {
            0.9
        } else if s > -1.45 {
            1.5
        } else {
            1.0
        };
        for k in 1..(top / 0.3_f64).round() as usize {
            local.push([s, -0.9 + n(), 0.3 * k as f64]);
        }
        for j in 0..=6 {
            local.push([s, -0.9 + 0.3 * j as f64, top + n()]);
        }
    }
    object_of(&local, x, y, yaw, 0.0)
}

/// The discovered object of `local` points (car frame) of a 4.5 x 1.8 x 1.5 m car at `(x, y,
/// yaw)`, its detection box off by `box_offset_m` along x.
fn object_of(local: &[[f64; 3]], x: f64, y: f64, yaw: f64, box_offset_m: f64) -> DiscoveredObject {
    let site_from_car = Pose2::new(x, y, yaw);
    let points: Vec<[f32; 3]> = local
        .iter()
        .map(|p| {
            let q = site_from_car.apply([p[0], p[1]]);
            [q[0] as f32, q[1] as f32, p[2] as f32]
        })
        .collect();
    let centre = site_from_car.apply([box_offset_m, 0.0]);
    DiscoveredObject {
        fitted: FittedBox {
            centre: [centre[0], centre[1], 0.75],
            length_m: 4.5,
            width_m: 1.8,
            height_m: 1.5,
            yaw: wrap_half_pi(yaw),
            criterion_value: 0.0,
        },
        score: 0.8,
        num_points: points.len() as u32,
        num_sensors: 1,
        num_frames: 1,
        sources: Vec::new(),
        point_time_s: Vec::new(),
        points,
    }
}

/// A tracklet over `frames`, one object per frame (index 0), the tracker's yaw modulo pi.
fn tracklet(frames: &[FrameObjects], velocity_mps: [f64; 2]) -> Tracklet {
    let entries = frames
        .iter()
        .map(|f| {
            let o = &f.objects[0].fitted;
            TrackletEntry {
                stamp_ns: f.stamp_ns,
                detection: Some(0),
                bbox: RotatedBox {
                    center_m: o.centre,
                    length_m: o.length_m,
                    width_m: o.width_m,
                    height_m: o.height_m,
                    yaw_rad: o.yaw,
                },
                velocity_mps: [velocity_mps[0], velocity_mps[1], 0.0],
            }
        })
        .collect();
    Tracklet {
        id: 1,
        entries,
        hits: frames.len() as u32,
        score: 0.8,
        heading_resolved: false,
    }
}

fn moving_car_frames(n: usize, velocity_mps: [f64; 2], yaw: f64) -> Vec<FrameObjects> {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.1;
            let offset = if k % 2 == 0 { 0.15 } else { -0.1 };
            FrameObjects {
                stamp_ns: k as i64 * FRAME_NS,
                objects: vec![car(
                    &mut rng,
                    10.0 + velocity_mps[0] * t,
                    5.0 + velocity_mps[1] * t,
                    yaw,
                    offset,
                )],
            }
        })
        .collect()
}

#[test]
fn stationary_stretch_gives_one_pose() {
    let frames = moving_car_frames(12, [0.0, 0.0], 0.3);
    let t = tracklet(&frames, [0.0, 0.0]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    let boxes = &tracks[0].boxes;
    assert_eq!(boxes.len(), 12);
    for b in boxes {
        assert_eq!(b.centre_m, boxes[0].centre_m);
        assert_eq!(b.yaw_rad, boxes[0].yaw_rad);
        assert_eq!(b.velocity_mps, [0.0, 0.0]);
    }
    // The one pose is the car's, not the detections' biased boxes.
    assert!((boxes[0].centre_m[0] - 10.0).abs() < 0.05, "{:?}", boxes[0]);
    assert!((boxes[0].centre_m[1] - 5.0).abs() < 0.05, "{:?}", boxes[0]);
}

/// Refinement parameters for the synthetic cars of these tests. Their instances stay misaligned
/// by a few centimetres along the length, which smears the aggregate's end faces; the wider 0.2 m
/// face band absorbs that. With the default 0.1 m band (what the simulated crossing favours) the
/// box comes out 4.73 m long for the 4.5 m car.
fn synthetic_params() -> RefineParams {
    RefineParams {
        edge_band_m: 0.2,
        ..RefineParams::default()
    }
}

#[test]
fn heading_follows_motion_and_velocity_comes_from_refined_centres() {
    // Driving towards -x: the boxes say yaw 0 (modulo pi); the motion says pi.
    let v = [-6.0, 0.0];
    let frames = moving_car_frames(15, v, std::f64::consts::PI);
    let t = tracklet(&frames, [0.0, 0.0]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    for b in &tracks[0].boxes {
        assert!(
            (wrap_pi(b.yaw_rad - std::f64::consts::PI)).abs() < 0.05,
            "{b:?}"
        );
        assert!((b.velocity_mps[0] - v[0]).abs() < 0.3, "{b:?}");
        assert!(b.velocity_mps[1].abs() < 0.3, "{b:?}");
    }
}

#[test]
fn aggregate_dimension_and_poses_recover_the_car_despite_biased_boxes() {
    let frames = moving_car_frames(10, [3.0, 2.0], (2.0_f64).atan2(3.0));
    let t = tracklet(&frames, [3.0, 2.0]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    let r = &tracks[0];
    assert!((r.size_lwh_m[0] - 4.5).abs() < 0.1, "{:?}", r.size_lwh_m);
    assert!((r.size_lwh_m[1] - 1.8).abs() < 0.08, "{:?}", r.size_lwh_m);
    for (b, f) in r.boxes.iter().zip(&frames) {
        let k = (f.stamp_ns / FRAME_NS) as f64 * 0.1;
        let (x, y) = (10.0 + 3.0 * k, 5.0 + 2.0 * k);
        assert!((b.centre_m[0] - x).hypot(b.centre_m[1] - y) < 0.06, "{b:?}");
    }
}

#[test]
fn short_tracklets_are_scored_down_or_dropped_without_a_factor() {
    let frames = moving_car_frames(4, [0.0, 0.0], 0.0);
    let t = tracklet(&frames, [0.0, 0.0]);
    let at = |hits: u32, factor: f64| {
        let params = RefineParams {
            min_tracklet_hits: hits,
            short_tracklet_score_factor: factor,
            ..RefineParams::default()
        };
        refine_offline(std::slice::from_ref(&t), &frames, &params).unwrap()
    };
    let long = at(4, 0.1);
    let short = at(5, 0.1);
    assert_eq!((long.len(), short.len()), (1, 1));
    assert_eq!(short[0].boxes.len(), long[0].boxes.len());
    assert!((short[0].score - 0.1 * long[0].score).abs() < 1e-12);
    for (s, l) in short[0].boxes.iter().zip(&long[0].boxes) {
        assert!((s.score - 0.1 * l.score).abs() < 1e-12);
        assert_eq!(s.centre_m, l.centre_m);
    }
    assert!(at(5, 0.0).is_empty());
    let bad = RefineParams {
        short_tracklet_score_factor: 1.5,
        ..RefineParams::default()
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("short_tracklet_score_factor")
    );
}

#[test]
fn coasting_frame_is_interpolated_between_refined_poses() {
    let frames = moving_car_frames(9, [5.0, 0.0], 0.0);
    let mut t = tracklet(&frames, [5.0, 0.0]);
    t.entries[4].detection = None;
    t.hits -= 1;
    let tracks = refine_offline(&[t], &frames, &RefineParams::default()).unwrap();
    let b = &tracks[0].boxes;
    assert_eq!(b.len(), 9);
    assert!(b[4].interpolated && b[4].num_points == 0);
    let mid = 0.5 * (b[3].centre_m[0] + b[5].centre_m[0]);
    assert!((b[4].centre_m[0] - mid).abs() < 1e-9);
    assert!(b[4].score < b[3].score);
}

#[test]
fn unknown_frame_is_a_typed_error() {
    let frames = moving_car_frames(6, [0.0, 0.0], 0.0);
    let t = tracklet(&frames, [0.0, 0.0]);
    let err = refine_offline(&[t], &frames[1..], &RefineParams::default()).unwrap_err();
    assert!(
        matches!(err, RefineError::UnknownFrame { stamp_ns: 0, .. }),
        "{err}"
    );
}

#[test]
fn invalid_parameter_names_its_key() {
    let params = RefineParams {
        height_quantile: 0.1,
        ..RefineParams::default()
    };
    let e = OnlineRefiner::new(params).unwrap_err().to_string();
    assert!(e.contains("height_quantile"), "{e}");
    let params = RefineParams {
        online_heading_points: 2,
        ..RefineParams::default()
    };
    let e = OnlineRefiner::new(params).unwrap_err().to_string();
    assert!(e.contains("online_heading_points"), "{e}");
    for q in [0.0, 1.5, f64::NAN] {
        let params = RefineParams {
            instance_width_quantile: Some(q),
            ..RefineParams::default()
        };
        let e = OnlineRefiner::new(params).unwrap_err().to_string();
        assert!(e.contains("instance_width_quantile"), "{e}");
        let params = RefineParams {
            instance_side_band_m: Some(q - 1.5),
            ..RefineParams::default()
        };
        let e = OnlineRefiner::new(params).unwrap_err().to_string();
        assert!(e.contains("instance_side_band_m"), "{e}");
    }
    let params = RefineParams {
        online_velocity_frames: Some(1),
        ..RefineParams::default()
    };
    let e = OnlineRefiner::new(params).unwrap_err().to_string();
    assert!(e.contains("online_velocity_frames"), "{e}");
}

#[test]
fn heading_search_on_a_subset_keeps_the_aggregate_box() {
    // An aggregate of four instances of the car: the box from every point and from 150.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 2);
    let mut agg = Vec::new();
    for _ in 0..4 {
        agg.extend(car(&mut rng, 0.0, 0.0, 0.0, 0.0).points);
    }
    for q in [0.01, 0.0] {
        let faces = aggregate_box::FaceParams {
            height_quantile: 1.0,
            extent_quantile: q,
            edge_band_m: 0.1,
            slice_m: 0.4,
        };
        let all = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
        let sub = aggregate_box::fit_aggregate(&agg, &faces, 150, None).unwrap();
        let (pose_all, size_all) = (all.from_box, all.size_lwh_m);
        let (pose_sub, size_sub) = (sub.from_box, sub.size_lwh_m);
        assert!(
            (pose_all.yaw_rad - pose_sub.yaw_rad).abs() < 0.02,
            "{pose_all:?} {pose_sub:?}"
        );
        for k in 0..3 {
            assert!(
                (size_all[k] - size_sub[k]).abs() < 0.03,
                "{size_all:?} {size_sub:?}"
            );
        }
        assert!((size_all[0] - 4.5).abs() < 0.05 && (size_all[1] - 1.8).abs() < 0.05);
    }
}

/// The simulator's car body: a 4.5 x 1.8 m body from 0.2 to 0.95 m and a 2.5 x 1.7 m cabin set
/// 0.3 m back, up to 1.5 m; every side of both sampled every 5 cm, 2 cm noise across each face.
fn car_with_cabin(rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    let mut points = Vec::new();
    let mut n = || rng.gen_range(-0.02..0.02);
    let parts = [(0.0, 4.5, 1.8, 0.2, 0.95), (-0.3, 2.5, 1.7, 0.95, 1.5)];
    for (cx, l, w, z0, z1) in parts {
        let (hl, hw): (f64, f64) = (0.5 * l, 0.5 * w);
        let rows = ((z1 - z0) / 0.05_f64).round() as usize;
        for r in 0..rows {
            let z = z0 + 0.05 * (r as f64 + 0.5);
            for i in 0..=(l / 0.05).round() as usize {
                let x = cx - hl + 0.05 * i as f64;
                points.push([x as f32, (-hw + n()) as f32, z as f32]);
                points.push([x as f32, (hw + n()) as f32, z as f32]);
            }
            for j in 0..=(w / 0.05).round() as usize {
                let y = -hw + 0.05 * j as f64;
                points.push([(cx - hl + n()) as f32, y as f32, z as f32]);
                points.push([(cx + hl + n()) as f32, y as f32, z as f32]);
            }
        }
    }
    for i in 0..50 {
        for j in 0..34 {
            let (x, y) = (-1.5 + 0.05 * f64::from(i), -0.82 + 0.05 * f64::from(j));
            points.push([x as f32, y as f32, (1.5 + n()) as f32]);
        }
    }
    points
}

/// The side heights of the unsliced fit.
fn mixed_sides(points: &[[f32; 3]]) -> Option<[f64; 2]> {
    let faces = aggregate_box::FaceParams {
        height_quantile: 0.99,
        extent_quantile: 0.01,
        edge_band_m: 0.1,
        slice_m: 0.0,
    };
    aggregate_box::fit_aggregate(points, &faces, 0, None)
        .unwrap()
        .sides_z_m
}

#[test]
fn sliced_faces_follow_the_body_and_not_the_narrower_cabin() {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 4);
    let points = car_with_cabin(&mut rng);
    let faces = |slice_m| aggregate_box::FaceParams {
        height_quantile: 0.99,
        extent_quantile: 0.01,
        edge_band_m: 0.1,
        slice_m,
    };
    let fitted = aggregate_box::fit_aggregate(&points, &faces(0.4), 0, None).unwrap();
    let sliced = fitted.size_lwh_m;
    let mixed = aggregate_box::fit_aggregate(&points, &faces(0.0), 0, None)
        .unwrap()
        .size_lwh_m;
    // All heights together, the sides' bands take in the cabin's sides 5 cm inside the body's
    // (the end faces' points near the corners still pull each band a few millimetres in).
    assert!(mixed[1] < sliced[1] - 0.004, "{mixed:?} {sliced:?}");
    assert!((sliced[1] - 1.8).abs() < 0.02, "{sliced:?}");
    assert!((sliced[0] - 4.5).abs() < 0.015, "{sliced:?}");
    // The top is the roof's band, not the 0.99 quantile on top of its noise.
    assert!((sliced[2] - 1.5).abs() < 0.01, "{sliced:?}");
    // The poses fit the points of the slices with the body's sides (up to 1.2 m: the third
    // slice holds the body's top 15 cm), not of the cabin's alone above.
    let [z0, z1] = fitted.sides_z_m.expect("side slices");
    assert!(z0.abs() < 1e-9 && (z1 - 1.2).abs() < 1e-9, "{z0} {z1}");
    assert_eq!(mixed_sides(&points), None);
}

/// `points` turned by `yaw_rad` about the origin.
fn turned(points: &[[f32; 3]], yaw_rad: f64) -> Vec<[f32; 3]> {
    let r = Pose2::new(0.0, 0.0, yaw_rad);
    points
        .iter()
        .map(|p| {
            let q = r.apply([f64::from(p[0]), f64::from(p[1])]);
            [q[0] as f32, q[1] as f32, p[2]]
        })
        .collect()
}

/// The faces of the default refinement.
fn default_faces() -> aggregate_box::FaceParams {
    aggregate_box::FaceParams::of(&RefineParams::default())
}

/// Bounds from `extents` with the cap at `cap_quantile` and the floor on or off.
fn bounds(
    extents: &[instances::OwnExtents],
    cap_quantile: Option<f64>,
    floor: bool,
) -> instances::InstanceBounds<'_> {
    instances::InstanceBounds {
        extents,
        cap_quantile,
        floor,
    }
}

/// Extents with the same spans and faces, `[x, y]`, 1.5 m high.
fn extents(xy: [f64; 2]) -> instances::OwnExtents {
    instances::OwnExtents {
        span_m: xy,
        faces_m: xy,
        top_m: 1.5,
    }
}

#[test]
fn width_cap_undoes_an_aggregate_widened_by_turned_instances() {
    // Nine views of the car, aligned with rotation errors up to 5 degrees (as the ICP leaves
    // sparse views seen end-on): the aggregate grows wider, each view alone does not.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 5);
    let views: Vec<Vec<[f32; 3]>> = (0..9).map(|_| car_with_cabin(&mut rng)).collect();
    let mut agg = Vec::new();
    for (k, v) in views.iter().enumerate() {
        agg.extend(turned(v, (k as f64 - 4.0).to_radians() * 1.25));
    }
    let own: Vec<instances::OwnExtents> = views
        .iter()
        .map(|v| instances::own_extents(v, 0.05).unwrap())
        .collect();
    let faces = default_faces();
    let plain = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
    let cap = bounds(&own, Some(0.9), false);
    let capped = aggregate_box::fit_aggregate(&agg, &faces, 0, Some(cap)).unwrap();
    assert!(plain.size_lwh_m[1] > 1.9, "{:?}", plain.size_lwh_m);
    // The views' own spans: 1.8 m and the noise of their extreme points (2 cm each side).
    assert!(
        (capped.size_lwh_m[1] - 1.8).abs() < 0.05,
        "{:?}",
        capped.size_lwh_m
    );
    // Only the width moves, and both sides by the same amount.
    assert_eq!(capped.size_lwh_m[0], plain.size_lwh_m[0]);
    assert_eq!(capped.size_lwh_m[2], plain.size_lwh_m[2]);
    let (a, b) = (capped.from_box, plain.from_box);
    assert!((a.x_m - b.x_m).abs() < 1e-9 && (a.y_m - b.y_m).abs() < 1e-9);
    assert_eq!(a.yaw_rad, b.yaw_rad);
    // The floor (the median view's faces, inside its span) does not widen it again.
    let both = aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, Some(0.9), true)));
    assert_eq!(both.unwrap().size_lwh_m, capped.size_lwh_m);
    // The same through the offline fit with the instances' end faces.
    let in_ref: Vec<Vec<[f32; 3]>> = views
        .iter()
        .enumerate()
        .map(|(k, v)| turned(v, (k as f64 - 4.0).to_radians() * 1.25))
        .collect();
    let fitted = aggregate_box::fit_to_instances(&agg, &in_ref, &faces, 0.5, Some(cap)).unwrap();
    assert!(
        (fitted.size_lwh_m[1] - capped.size_lwh_m[1]).abs() < 1e-9,
        "{:?}",
        fitted.size_lwh_m
    );
}

#[test]
fn instances_wider_than_the_aggregate_widen_it_only_to_their_median_faces() {
    // Instances wider than the aggregate (range noise on their extreme points, clutter merged
    // into some): the cap alone leaves the box; the floor takes it to the median instance's
    // faces, here 1.95 m, not to the widest instance's.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 6);
    let agg = car_with_cabin(&mut rng);
    let faces = default_faces();
    let plain = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
    let own = [[4.6, 1.95], [4.5, 1.9], [5.2, 2.6]].map(extents);
    let capped =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, Some(0.5), false)));
    assert_eq!(capped.unwrap(), plain);
    let floored =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, Some(0.9), true)));
    let size = floored.unwrap().size_lwh_m;
    assert!((size[1] - 1.95).abs() < 1e-9, "{size:?} {plain:?}");
    assert_eq!(size[0], plain.size_lwh_m[0]);
}

#[test]
fn width_floor_restores_a_far_side_that_few_points_sample() {
    // A parked car seen from one side, thirty times: of its far side each view holds a few
    // points only (as on a roof's edge). The aggregate's quantile face of that side moves in
    // over the interior points beside it; the median view's faces do not.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 9);
    let views: Vec<Vec<[f32; 3]>> = (0..30)
        .map(|_| {
            let mut k = 0;
            car_with_cabin(&mut rng)
                .into_iter()
                .filter(|p| {
                    k += 1;
                    p[1] > -0.7 || k % 60 == 0
                })
                .collect()
        })
        .collect();
    let agg: Vec<[f32; 3]> = views.concat();
    let own: Vec<instances::OwnExtents> = views
        .iter()
        .map(|v| instances::own_extents(v, 0.05).unwrap())
        .collect();
    let faces = default_faces();
    let plain = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
    let floored =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, None, true))).unwrap();
    assert!(plain.size_lwh_m[1] < 1.75, "{:?}", plain.size_lwh_m);
    assert!(
        (floored.size_lwh_m[1] - 1.8).abs() < 0.03,
        "{:?} {:?}",
        floored.size_lwh_m,
        plain.size_lwh_m
    );
    assert_eq!(floored.size_lwh_m[0], plain.size_lwh_m[0]);
    // A cap below the floor wins (an instance's faces lie within its span, so only a cap
    // quantile below the median can cross the floor).
    let crossed = [instances::OwnExtents {
        span_m: [4.5, 1.85],
        faces_m: [4.5, 1.9],
        top_m: 1.5,
    }; 3];
    let capped =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&crossed, Some(0.5), true)));
    assert!((capped.unwrap().size_lwh_m[1] - 1.85).abs() < 1e-9);
    // The floor never makes a box wider than it is long.
    let wide = [[4.5, 5.0]; 3].map(extents);
    let floored =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&wide, None, true))).unwrap();
    assert!(
        (floored.size_lwh_m[1] - plain.size_lwh_m[0]).abs() < 1e-9,
        "{:?}",
        floored.size_lwh_m
    );
}

#[test]
fn crown_over_some_instances_does_not_raise_the_box() {
    // A parked car under a tree: four views of ten hold a patch of the crown 3.5-4.2 m up.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 10);
    let views: Vec<Vec<[f32; 3]>> = (0..10)
        .map(|k| {
            let mut v = car_with_cabin(&mut rng);
            if k % 3 == 0 {
                for i in 0..400 {
                    let (x, y) = (rng.gen_range(-2.0..2.0), rng.gen_range(-1.0..1.0));
                    v.push([x, y, 3.5 + 0.7 * (i as f32 / 400.0)]);
                }
            }
            v
        })
        .collect();
    let agg = views.concat();
    let own: Vec<instances::OwnExtents> = views
        .iter()
        .map(|v| instances::own_extents(v, 0.05).unwrap())
        .collect();
    let faces = default_faces();
    let plain = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
    let bounded =
        aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, None, false))).unwrap();
    assert!(plain.size_lwh_m[2] > 3.5, "{:?}", plain.size_lwh_m);
    assert!(
        (bounded.size_lwh_m[2] - 1.5).abs() < 0.03,
        "{:?}",
        bounded.size_lwh_m
    );
}

#[test]
fn width_bounds_read_the_instances_lengthwise_axis_when_the_box_is_turned() {
    // The reference's box was turned by pi/2 (its x across the car), and so are the instances
    // aligned to it: their extents across the car are along their own x.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 7);
    let agg = turned(&car_with_cabin(&mut rng), std::f64::consts::FRAC_PI_2);
    let faces = default_faces();
    let plain = aggregate_box::fit_aggregate(&agg, &faces, 0, None).unwrap();
    assert!(
        (wrap_half_pi(plain.from_box.yaw_rad).abs() - std::f64::consts::FRAC_PI_2).abs() < 0.05
    );
    for target in [1.7, 1.9] {
        let own = [[target, 4.5]; 3].map(extents);
        let fitted =
            aggregate_box::fit_aggregate(&agg, &faces, 0, Some(bounds(&own, Some(0.9), true)));
        let size = fitted.unwrap().size_lwh_m;
        assert!((size[1] - target).abs() < 1e-9, "{size:?} {plain:?}");
        assert_eq!(size[0], plain.size_lwh_m[0]);
    }
}

#[test]
fn own_extents_are_those_of_the_instance_in_its_box() {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 8);
    let params = RefineParams::default();
    let object = car(&mut rng, 10.0, -3.0, 0.6, 0.3);
    let inst = instances::Instance::new(&object, 0.6, [0.0, 0.0], &params);
    let e = inst.own_extents(&params).expect("extents");
    let [l, w] = e.span_m;
    assert!((l - 4.5).abs() < 0.03 && (w - 1.8).abs() < 0.03, "{e:?}");
    // The faces sit inside the extreme points, by about the noise (1 cm here).
    for k in 0..2 {
        assert!(
            e.faces_m[k] < e.span_m[k] && e.faces_m[k] > e.span_m[k] - 0.03,
            "{e:?}"
        );
    }
    let mut sparse = object.clone();
    sparse.points.truncate(5);
    sparse.num_points = 5;
    let inst = instances::Instance::new(&sparse, 0.6, [0.0, 0.0], &params);
    assert_eq!(inst.own_extents(&params), None);
}

#[test]
fn online_refiner_grows_a_bounded_aggregate_and_keeps_one_box_per_track() {
    let frames = moving_car_frames(20, [4.0, 0.0], 0.0);
    let params = RefineParams::default();
    let mut online = OnlineRefiner::new(params).unwrap();
    let mut last = Vec::new();
    for f in &frames {
        let o = &f.objects[0].fitted;
        let out = TrackOutput {
            id: 3,
            bbox: RotatedBox {
                center_m: o.centre,
                length_m: o.length_m,
                width_m: o.width_m,
                height_m: o.height_m,
                yaw_rad: 0.0,
            },
            velocity_mps: [4.0, 0.0, 0.0],
            detection: Some(0),
            hits: 5,
            age_frames: 5,
            time_since_hit_s: 0.0,
            score: 0.8,
            heading_resolved: true,
        };
        last = online.update(f.stamp_ns, &[out], &f.objects);
        assert_eq!(last.len(), 1);
    }
    let b = last[0];
    // Online, the aggregate is longer than the car by up to a few decimetres (instances aligned
    // with fewer ICP iterations, each error kept in the growing aggregate).
    assert!(
        (b.length_m - 4.5).abs() < 0.3 && (b.width_m - 1.8).abs() < 0.1,
        "{b:?}"
    );
    // Capped at each refit, at most twice the cap and one instance in between.
    let largest_instance = frames
        .iter()
        .map(|f| f.objects[0].points.len())
        .max()
        .unwrap();
    assert!(
        online.max_aggregate_len() <= 2 * params.online_max_aggregate_points + largest_instance
    );
    // A track that is no longer reported loses its state.
    online.update(frames.len() as i64 * FRAME_NS, &[], &[]);
    assert_eq!(online.num_tracks(), 0);
}

#[test]
fn online_bounds_keep_the_last_instances_and_skip_merged_ones() {
    // A car crawling past for 130 frames: its track keeps the own extents of its last
    // `WIDTH_MEMORY` aligned instances, no more.
    let frames = moving_car_frames(130, [0.5, 0.0], 0.0);
    let mut online = OnlineRefiner::new(RefineParams::default()).unwrap();
    for (k, f) in frames.iter().enumerate() {
        let mut out = output_of(4, &f.objects[0], Some(0));
        out.velocity_mps = [0.5, 0.0, 0.0];
        out.heading_resolved = true;
        online.update(f.stamp_ns, &[out], &f.objects);
        assert_eq!(online.max_extents_len(), (k + 1).min(online::WIDTH_MEMORY));
    }

    // A frame whose instance is the car merged with one right behind it (9.5 m long) is neither
    // aligned nor kept for the bounds, and the box keeps the car's dimension.
    let frames = moving_car_frames(12, [4.0, 0.0], 0.0);
    let mut online = OnlineRefiner::new(RefineParams::default()).unwrap();
    let mut last = None;
    for f in &frames[..11] {
        let mut out = output_of(4, &f.objects[0], Some(0));
        out.velocity_mps = [4.0, 0.0, 0.0];
        out.heading_resolved = true;
        last = online.update(f.stamp_ns, &[out], &f.objects).pop();
    }
    let before = last.unwrap();
    assert_eq!(online.max_extents_len(), 11);
    let f = &frames[11];
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 9);
    let c = f.objects[0].fitted.centre;
    let mut merged = car(&mut rng, c[0] - 2.5, c[1], 0.0, 0.0);
    merged.points.extend_from_slice(&f.objects[0].points);
    merged.num_points = merged.points.len() as u32;
    merged.fitted.centre = [c[0] - 2.5, c[1], 0.75];
    merged.fitted.length_m = 9.5;
    let mut out = output_of(4, &merged, Some(0));
    out.velocity_mps = [4.0, 0.0, 0.0];
    out.heading_resolved = true;
    let after = online.update(f.stamp_ns, &[out], &[merged]).pop().unwrap();
    assert_eq!(online.max_extents_len(), 11);
    assert_eq!(
        [after.length_m, after.width_m, after.height_m],
        [before.length_m, before.width_m, before.height_m]
    );
}

/// A stream of cars, each driving past for 15 frames; a new one enters every 10 frames, so at
/// most two are in view at once.
fn passing_cars(frames: usize) -> Vec<FrameObjects> {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 1);
    (0..frames)
        .map(|k| {
            let mut objects = Vec::new();
            for car_k in 0..=k / 10 {
                let age = k - car_k * 10;
                if age < 15 {
                    let x = -10.0 + 0.8 * age as f64;
                    objects.push(car(&mut rng, x, 4.0 * (car_k % 3) as f64, 0.0, 0.05));
                }
            }
            FrameObjects {
                stamp_ns: k as i64 * FRAME_NS,
                objects,
            }
        })
        .collect()
}

#[test]
fn streaming_labeler_matches_batch_refinement_and_bounds_its_buffer() {
    let frames = passing_cars(200);
    let tracker = TrackerParams::default();
    let refine = RefineParams::default();
    let (streamed, max_buffered) = stream_offline(&frames, tracker, refine);
    let batch =
        refine_offline(&batch_tracker_tracklets(&frames, tracker), &frames, &refine).unwrap();
    assert_eq!(batch.len(), 20, "one track per car");
    assert_eq!(streamed, batch);
    // A car is tracked for 15 frames and coasts until max_age_s: the buffer holds a few tracks'
    // lifetimes, never the whole stream.
    assert!(max_buffered <= 30, "buffered {max_buffered} of 200 frames");
}

#[test]
fn online_velocity_follows_the_refined_centres_not_a_lagging_kalman_filter() {
    // A car at 4 m/s whose tracker still says 2.5 m/s (a Kalman filter catching up): once three
    // centres are refined, the online velocity is their line's; without the option, the
    // tracker's.
    let frames = moving_car_frames(12, [4.0, 0.0], 0.0);
    let run = |params: RefineParams| -> Vec<[f64; 2]> {
        let mut online = OnlineRefiner::new(params).unwrap();
        frames
            .iter()
            .map(|f| {
                let mut out = output_of(3, &f.objects[0], Some(0));
                out.velocity_mps = [2.5, 0.4, 0.0];
                out.heading_resolved = true;
                online.update(f.stamp_ns, &[out], &f.objects)[0].velocity_mps
            })
            .collect()
    };
    let refined = run(RefineParams::default());
    for v in &refined[..2] {
        assert_eq!(*v, [2.5, 0.4]);
    }
    for v in &refined[2..] {
        assert!((v[0] - 4.0).abs() < 0.3 && v[1].abs() < 0.2, "{refined:?}");
    }
    let kalman = run(RefineParams {
        online_velocity_frames: None,
        ..RefineParams::default()
    });
    assert!(kalman.iter().all(|v| *v == [2.5, 0.4]), "{kalman:?}");
}

#[test]
fn online_motion_state_stays_on_the_kalman_speed() {
    // A standing car the tracker believes creeps at 0.5 m/s: its velocity is the refined
    // centres' (about zero), its motion state the tracker's (moving), which the traffic field
    // and the attributes need steady.
    let frames = moving_car_frames(8, [0.0, 0.0], 0.0);
    let mut online = OnlineRefiner::new(RefineParams::default()).unwrap();
    let mut last = None;
    for f in &frames {
        let mut out = output_of(5, &f.objects[0], Some(0));
        out.velocity_mps = [0.5, 0.0, 0.0];
        out.heading_resolved = true;
        last = online.update(f.stamp_ns, &[out], &f.objects).pop();
    }
    let b = last.unwrap();
    assert!(b.velocity_mps[0].hypot(b.velocity_mps[1]) < 0.1, "{b:?}");
    assert_eq!(b.motion, MotionState::Moving);
}

/// The tracker's output for `object` as track `id` (`detection: None` while coasting).
fn output_of(id: u32, object: &DiscoveredObject, detection: Option<usize>) -> TrackOutput {
    let o = &object.fitted;
    TrackOutput {
        id,
        bbox: RotatedBox {
            center_m: o.centre,
            length_m: o.length_m,
            width_m: o.width_m,
            height_m: o.height_m,
            yaw_rad: o.yaw,
        },
        velocity_mps: [3.0, 0.5, 0.0],
        detection,
        hits: 5,
        age_frames: 5,
        time_since_hit_s: 0.0,
        score: 0.8,
        heading_resolved: false,
    }
}

#[test]
fn online_refiner_is_deterministic_and_tracks_are_independent() {
    // Six cars; tracks start at different frames, some frames coast, and the outputs come in
    // no particular order.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 1);
    let frames: Vec<FrameObjects> = (0..16)
        .map(|k| {
            let t = k as f64 * 0.1;
            FrameObjects {
                stamp_ns: k as i64 * FRAME_NS,
                objects: (0..6)
                    .map(|c| {
                        let offset = if (k + c) % 2 == 0 { 0.12 } else { -0.08 };
                        car(
                            &mut rng,
                            12.0 * c as f64 + 3.0 * t,
                            -4.0 + 2.0 * c as f64 + 0.5 * t,
                            0.2 * c as f64,
                            offset,
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    let outputs = |k: usize, only: Option<u32>| -> Vec<TrackOutput> {
        let mut out: Vec<TrackOutput> = (0..6_u32)
            .filter(|&c| k >= c as usize && only.is_none_or(|o| o == c))
            .map(|c| {
                let coasting = (k + c as usize) % 5 == 4;
                let detection = (!coasting).then_some(c as usize);
                output_of(10 + c, &frames[k].objects[c as usize], detection)
            })
            .collect();
        out.reverse();
        let turn = k % 3 % out.len().max(1);
        out.rotate_left(turn);
        out
    };
    let run = |only: Option<u32>| -> Vec<Vec<RefinedBox>> {
        let mut online = OnlineRefiner::new(RefineParams::default()).unwrap();
        frames
            .iter()
            .enumerate()
            .map(|(k, f)| online.update(f.stamp_ns, &outputs(k, only), &f.objects))
            .collect()
    };
    let in_pool = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run(None))
    };
    let one = in_pool(1);
    assert_eq!(one, in_pool(2));
    assert_eq!(one, in_pool(4));
    // Boxes come by track id, and each track's boxes are those it gets refined alone.
    for boxes in &one {
        assert!(boxes.windows(2).all(|w| w[0].track_id < w[1].track_id));
    }
    assert!(one.iter().any(|b| b.iter().any(|b| b.interpolated)));
    for c in 0..6_u32 {
        let alone = run(Some(c));
        let mixed: Vec<Vec<RefinedBox>> = one
            .iter()
            .map(|b| b.iter().copied().filter(|b| b.track_id == 10 + c).collect())
            .collect();
        assert_eq!(alone, mixed, "track {}", 10 + c);
    }
}

/// Frames of one car along +x from `x0`, at `x_at(k)` in frame `k`, heading `yaw_at(k)`.
fn car_frames(
    n: usize,
    x_at: impl Fn(usize) -> f64,
    yaw_at: impl Fn(usize) -> f64,
) -> Vec<FrameObjects> {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    (0..n)
        .map(|k| FrameObjects {
            stamp_ns: k as i64 * FRAME_NS,
            objects: vec![car(&mut rng, x_at(k), 5.0, yaw_at(k), 0.0)],
        })
        .collect()
}

#[test]
fn labels_carry_moving_stopped_and_parked_attributes() {
    // Waits 15 frames, then drives off at 5 m/s along +x.
    let x = |k: usize| 10.0 + 0.5 * k.saturating_sub(15) as f64;
    let frames = car_frames(30, x, |_| 0.0);
    let t = tracklet(&frames, [0.0, 0.0]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    let b = &tracks[0].boxes;
    // The Theil-Sen line over 5 frames each side turns within a few frames of the start.
    for (k, x) in b.iter().enumerate().take(12) {
        assert_eq!(x.motion, MotionState::Stopped, "frame {k}: {x:?}");
    }
    for (k, x) in b.iter().enumerate().skip(19) {
        assert_eq!(x.motion, MotionState::Moving, "frame {k}: {x:?}");
    }
    assert_eq!(b[20].detection_box().attribute_name, "vehicle.moving");
    assert_eq!(b[0].detection_box().attribute_name, "vehicle.stopped");

    let frames = car_frames(20, |_| 10.0, |_| 0.0);
    let t = tracklet(&frames, [0.0, 0.0]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    assert!(
        tracks[0]
            .boxes
            .iter()
            .all(|b| b.detection_box().attribute_name == "vehicle.parked")
    );
}

#[test]
fn motion_state_thresholds() {
    assert_eq!(MotionState::classify(0.3, false, 0.3), MotionState::Moving);
    assert_eq!(MotionState::classify(0.29, true, 0.3), MotionState::Stopped);
    assert_eq!(MotionState::classify(0.0, false, 0.3), MotionState::Parked);
}

#[test]
fn a_slow_car_along_y_keeps_one_heading() {
    // 0.8 m/s along +y: too slow to resolve the heading from motion (1.5 m/s), and its boxes'
    // yaw straddles pi/2, where a wrap into (-pi/2, pi/2] flips between -pi/2 and pi/2.
    let half_pi = std::f64::consts::FRAC_PI_2;
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    let frames: Vec<FrameObjects> = (0..20)
        .map(|k| {
            let yaw = half_pi + if k % 2 == 0 { 0.01 } else { -0.01 };
            FrameObjects {
                stamp_ns: k as i64 * FRAME_NS,
                objects: vec![car(&mut rng, 10.0, 5.0 + 0.08 * k as f64, yaw, 0.0)],
            }
        })
        .collect();
    let t = tracklet(&frames, [0.0, 0.8]);
    let tracks = refine_offline(&[t], &frames, &synthetic_params()).unwrap();
    let b = &tracks[0].boxes;
    assert_eq!(b.len(), 20);
    for x in b {
        assert!(
            wrap_pi(x.yaw_rad - b[0].yaw_rad).abs() < 0.1,
            "{x:?} vs {:?}",
            b[0]
        );
        assert!(wrap_half_pi(x.yaw_rad - half_pi).abs() < 0.1, "{x:?}");
        assert_eq!(x.motion, MotionState::Moving);
    }
}

#[test]
fn a_centre_off_its_neighbours_line_moves_onto_it() {
    // 4 m/s along +x; in frame 8 the instance's points (and box) sit 1.2 m ahead of the car,
    // as when the ICP slides a partly seen instance along its object.
    let x = |k: usize| 10.0 + 0.4 * k as f64 + if k == 8 { 1.2 } else { 0.0 };
    let frames = car_frames(17, x, |_| 0.0);
    let t = tracklet(&frames, [4.0, 0.0]);
    let run = |outlier: Option<f64>| {
        let params = RefineParams {
            trajectory_outlier_m: outlier,
            ..synthetic_params()
        };
        refine_offline(std::slice::from_ref(&t), &frames, &params).unwrap()[0].boxes[8]
    };
    let kept = run(None);
    assert!((kept.centre_m[0] - 14.4).abs() < 0.1, "{kept:?}");
    let moved = run(Some(0.3));
    assert!((moved.centre_m[0] - 13.2).abs() < 0.1, "{moved:?}");
    assert!((moved.velocity_mps[0] - 4.0).abs() < 0.2, "{moved:?}");
}

#[test]
fn a_parked_car_faces_with_the_traffic_beside_it_streamed_as_batch() {
    // The passing cars, mirrored, drive along -x in lanes y = 0, 4, 8; beside them a parked
    // car at y = -3.5, whose boxes (yaw 0 modulo pi) say nothing of its direction.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 2);
    let mut frames = passing_cars(60);
    for f in &mut frames {
        f.objects.push(car(&mut rng, -4.0, -3.5, 0.0, 0.0));
        for o in &mut f.objects {
            for p in &mut o.points {
                p[0] = -p[0];
            }
            o.fitted.centre[0] = -o.fitted.centre[0];
        }
    }
    let tracker = TrackerParams::default();
    let refine = RefineParams::default();
    let (streamed, _) = stream_offline(&frames, tracker, refine);
    let batch =
        refine_offline(&batch_tracker_tracklets(&frames, tracker), &frames, &refine).unwrap();
    assert_eq!(streamed, batch);
    let parked: Vec<&RefinedTrack> = batch.iter().filter(|t| !t.heading_resolved).collect();
    assert_eq!(parked.len(), 1, "{batch:?}");
    assert_eq!(parked[0].boxes.len(), 60);
    for b in &parked[0].boxes {
        assert!((b.centre_m[1] + 3.5).abs() < 0.1, "{b:?}");
        assert!(
            wrap_pi(b.yaw_rad - std::f64::consts::PI).abs() < 0.1,
            "{b:?}"
        );
        assert_eq!(b.motion, MotionState::Parked);
    }
    // Without the traffic context it keeps the direction its boxes gave it.
    let alone = refine_offline(
        &batch_tracker_tracklets(&frames, tracker),
        &frames,
        &RefineParams {
            traffic_context: false,
            ..refine
        },
    )
    .unwrap();
    let alone = alone.iter().find(|t| !t.heading_resolved).unwrap();
    assert!(
        wrap_pi(alone.boxes[0].yaw_rad).abs() < 0.1,
        "{:?}",
        alone.boxes[0]
    );
}

#[test]
fn a_parked_car_faces_the_way_its_shape_says_against_the_traffic_beside_it() {
    // The scene above, with the parked car shaped (bonnet, cabin, boot) and facing +x, against
    // the traffic beside it (which drives along -x after the mirroring).
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 3);
    let mut frames = passing_cars(60);
    for f in &mut frames {
        for o in &mut f.objects {
            for p in &mut o.points {
                p[0] = -p[0];
            }
            o.fitted.centre[0] = -o.fitted.centre[0];
        }
        f.objects.push(shaped_car(&mut rng, 4.0, -3.5, 0.0));
    }
    let tracker = TrackerParams::default();
    let tracklets = batch_tracker_tracklets(&frames, tracker);
    let parked_yaws = |refine: &RefineParams| -> (bool, Vec<f64>) {
        let tracks = refine_offline(&tracklets, &frames, refine).unwrap();
        let parked: Vec<&RefinedTrack> = tracks.iter().filter(|t| !t.heading_resolved).collect();
        assert_eq!(parked.len(), 1, "{tracks:?}");
        let t = parked[0];
        assert_eq!(t.boxes.len(), 60);
        (
            t.heading_from_shape,
            t.boxes.iter().map(|b| b.yaw_rad).collect(),
        )
    };
    let refine = RefineParams::default();
    let (from_shape, yaws) = parked_yaws(&refine);
    assert!(from_shape);
    for y in yaws {
        assert!(wrap_pi(y).abs() < 0.1, "faces +x as its shape says: {y}");
    }
    // Without the shape the traffic beside it turns it round.
    let (from_shape, yaws) = parked_yaws(&RefineParams {
        shape_heading: ShapeHeadingParams {
            enabled: false,
            ..refine.shape_heading
        },
        ..refine
    });
    assert!(!from_shape);
    for y in yaws {
        assert!(
            wrap_pi(y - std::f64::consts::PI).abs() < 0.1,
            "faces with the traffic: {y}"
        );
    }
    // Put the other way round, the shape turns it to -x.
    for f in &mut frames {
        let o = f.objects.last_mut().unwrap();
        *o = shaped_car(&mut rng, 4.0, -3.5, std::f64::consts::PI);
    }
    let tracklets = batch_tracker_tracklets(&frames, tracker);
    let tracks = refine_offline(&tracklets, &frames, &refine).unwrap();
    let parked = tracks.iter().find(|t| !t.heading_resolved).unwrap();
    assert!(parked.heading_from_shape);
    for b in &parked.boxes {
        assert!(
            wrap_pi(b.yaw_rad - std::f64::consts::PI).abs() < 0.1,
            "{b:?}"
        );
        assert_eq!(b.heading_source, HeadingSource::Shape);
    }
    // The traffic's own boxes rest on their motion.
    let moving = tracks.iter().filter(|t| t.heading_resolved);
    assert!(moving.clone().count() > 0);
    for b in moving.flat_map(|t| &t.boxes) {
        assert_eq!(b.heading_source, HeadingSource::Motion);
    }
}

/// The refined tracks of a streaming offline [`Labeler`] over `frames`, by track id, and the most
/// frames it held at once.
fn stream_offline(
    frames: &[FrameObjects],
    tracker: TrackerParams,
    refine: RefineParams,
) -> (Vec<RefinedTrack>, usize) {
    let stages = LabelStages {
        online: false,
        offline: true,
    };
    let mut labeler = Labeler::new(tracker, refine, stages).unwrap();
    let mut streamed = Vec::new();
    let mut max_buffered = 0;
    for f in frames {
        streamed.extend(labeler.push(f.stamp_ns, f.objects.clone()).unwrap().offline);
        max_buffered = max_buffered.max(labeler.buffered_frames());
    }
    let (_, rest) = labeler.finish().unwrap();
    streamed.extend(rest);
    streamed.sort_by_key(|t| t.track_id);
    (streamed, max_buffered)
}

/// The tracklets of a batch tracker run over `frames`.
fn batch_tracker_tracklets(frames: &[FrameObjects], params: TrackerParams) -> Vec<Tracklet> {
    let mut tracker = Tracker::new(params).unwrap();
    for f in frames {
        let dets: Vec<Detection> = f
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| Detection::from_discovered(o, i))
            .collect();
        tracker.update(f.stamp_ns, &dets).unwrap();
    }
    tracker.finish()
}

#[test]
fn online_a_parked_car_turns_to_the_traffic_once_it_has_passed() {
    // A car drives along -x at 8 m/s in the lane y = 0 (track 1, heading resolved); a car is
    // parked at y = -3.5 (track 2), its boxes yaw 0 modulo pi.
    let pi = std::f64::consts::PI;
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED + 3);
    let mut online = OnlineRefiner::new(RefineParams::default()).unwrap();
    let mut parked_yaws = Vec::new();
    for k in 0..30 {
        let mover = car(&mut rng, 25.0 - 0.8 * k as f64, 0.0, pi, 0.0);
        let parked = car(&mut rng, 0.0, -3.5, 0.0, 0.0);
        let mut m = output_of(1, &mover, Some(0));
        m.bbox.yaw_rad = pi;
        m.velocity_mps = [-8.0, 0.0, 0.0];
        m.heading_resolved = true;
        let mut s = output_of(2, &parked, Some(1));
        s.velocity_mps = [0.0, 0.0, 0.0];
        let boxes = online.update(k as i64 * FRAME_NS, &[m, s], &[mover, parked]);
        let b = boxes.iter().find(|b| b.track_id == 2).unwrap();
        assert_eq!(b.motion, MotionState::Parked);
        parked_yaws.push(b.yaw_rad);
    }
    // At first nothing has passed; once the mover's boxes reach beside it, it faces -x for good.
    assert!(wrap_pi(parked_yaws[0]).abs() < 0.1, "{parked_yaws:?}");
    assert!(
        parked_yaws[20..]
            .iter()
            .all(|y| wrap_pi(y - pi).abs() < 0.1),
        "{parked_yaws:?}"
    );
}
