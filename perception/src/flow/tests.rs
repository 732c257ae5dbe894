//! Behaviour tests of ICP-Flow on synthetic scenes.

use super::*;
use icp::stride_sample;
use nalgebra::{Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seed of the synthetic scenes' noise.
const SCENE_SEED: u64 = 2024;

/// Points per synthetic car scan (about what an OS1-64 puts on a car at 15 m).
const CAR_POINTS: usize = 600;

/// Frame gap of a 10 Hz LiDAR, seconds.
const DT_S: f64 = 0.1;

/// `n` points drawn uniformly on the two visible faces of a car (an L seen from a corner): the long
/// side (4.5 m along the local x) and the rear (1.8 m along the local y), 1.5 m tall from 0.2 m up.
/// Each frame draws its own points, as a LiDAR hits different surface points every sweep. Local
/// frame: rear-left corner at the origin.
fn l_car(n: usize, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    let (long, rear) = (4.5f32, 1.8f32);
    (0..n)
        .map(|_| {
            let u = rng.gen_range(0.0..long + rear);
            let z = rng.gen_range(0.2..1.7);
            if u < long {
                [u, 0.0, z]
            } else {
                [0.0, u - long, z]
            }
        })
        .collect()
}

fn transformed(t: &Isometry3<f64>, pts: &[[f32; 3]]) -> Vec<[f32; 3]> {
    pts.iter().map(|&p| apply(t, p)).collect()
}

fn with_noise(pts: &[[f32; 3]], sigma_m: f32, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    pts.iter()
        .map(|p| p.map(|v| v + rng.gen_range(-sigma_m..sigma_m)))
        .collect()
}

/// Where the car stands in the site frame: 20 m east of the origin, heading 30 degrees.
fn car_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(20.0, 5.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 30f64.to_radians()),
    )
}

/// A motion of the car by `forward_m` along its heading with `yaw_deg` of turn about its centre.
fn car_motion(forward_m: f64, yaw_deg: f64) -> Isometry3<f64> {
    let pose = car_pose();
    let centre_local = nalgebra::Point3::new(2.25, 0.9, 0.95);
    let local = Isometry3::from_parts(
        Translation3::new(forward_m, 0.0, 0.0),
        UnitQuaternion::identity(),
    ) * Isometry3::rotation_wrt_point(
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
        centre_local,
    );
    pose * local * pose.inverse()
}

/// A static backdrop: a 12 m x 3 m fence (a plane, too long to be a vehicle) and a kerbside box.
fn backdrop(rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    let mut pts = Vec::new();
    for i in 0..120 {
        for k in 0..15 {
            pts.push([-10.0 + i as f32 * 0.1, -8.0, 0.2 * k as f32]);
        }
    }
    for i in 0..20 {
        for k in 0..10 {
            pts.push([5.0 + i as f32 * 0.1, -4.0, 0.1 * k as f32]);
            pts.push([5.0, -4.0 + i as f32 * 0.05, 0.1 * k as f32]);
        }
    }
    with_noise(&pts, 0.01, rng)
}

fn max_norm(v: &[[f32; 3]]) -> f32 {
    v.iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
        .fold(0.0, f32::max)
}

#[test]
fn icp_converges_from_the_histogram_init_on_an_l_car_moved_1_2_m_and_turned_3_degrees() {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 3);
    let pose = car_pose();
    let truth = car_motion(1.2, 3.0);
    let src = transformed(&pose, &l_car(CAR_POINTS, &mut rng));
    let dst = transformed(&(truth * pose), &l_car(CAR_POINTS, &mut rng));
    let p = FlowParams::default();
    let hist = HistSettings {
        bin_m: p.hist_bin_m,
        max_translation_m: 2.5,
        max_points: p.hist_max_points,
        top_k: p.hist_top_k,
        nms_radius_bins: p.hist_nms_radius_bins,
    };
    let hs = stride_sample(&src, hist.max_points);
    let hd = stride_sample(&dst, hist.max_points);
    let peaks = histogram_peaks(&hs, &hd, &hist);
    let tree = PartTree::new(dst.clone()).unwrap();
    for t in &peaks {
        eprintln!(
            "peak {:?} score {}",
            t,
            mean_nn_distance_m(&hs, &Isometry3::translation(t.x, t.y, t.z), &tree)
        );
    }
    let init = peaks
        .iter()
        .map(|t| Isometry3::translation(t.x, t.y, t.z))
        .min_by(|a, b| {
            mean_nn_distance_m(&hs, a, &tree).total_cmp(&mean_nn_distance_m(&hs, b, &tree))
        })
        .unwrap();
    // The vote lands within a couple of bins of the centroid motion.
    let c = nalgebra::Point3::from(
        src.iter()
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
            .sum::<Vector3<f64>>()
            / src.len() as f64,
    );
    let true_shift = truth * c - c;
    assert!(
        (init.translation.vector - true_shift).norm() < 0.5,
        "init {:?} vs {:?}",
        init.translation.vector,
        true_shift
    );
    let settings = IcpSettings {
        initial_correspondence_m: p.icp_initial_correspondence_m,
        max_correspondence_m: p.icp_max_correspondence_m,
        max_iterations: p.icp_max_iterations,
        convergence_m: p.icp_convergence_m,
    };
    let query = stride_sample(&src, p.icp_max_points);
    let (fit, iterations) = icp::icp(&query, &tree, init, &settings);
    eprintln!(
        "iters {iterations} init {:?} fit {:?} truth {:?}",
        init.translation.vector, fit.translation.vector, truth.translation.vector
    );
    assert!(iterations >= 2);
    let err_t = (fit * c - truth * c).norm();
    let err_r = fit.rotation.angle_to(&truth.rotation).to_degrees();
    assert!(err_t < 0.08, "centroid error {err_t} m");
    assert!(err_r < 1.0, "rotation error {err_r} deg");
    // And the whole pipeline gives every source point its true flow.
    let r = icp_flow(&src, &dst, DT_S, &p).unwrap();
    assert_eq!(r.motions.len(), 1);
    for (q, f) in src.iter().zip(&r.flow_m) {
        let t = apply(&truth, *q);
        let e = (0..3)
            .map(|k| (q[k] + f[k] - t[k]).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(e < 0.1, "point error {e} m");
    }
}

#[test]
fn static_scene_gives_zero_flow() {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
    let pose = car_pose();
    let parked = transformed(&pose, &l_car(CAR_POINTS, &mut rng));
    let mut src = backdrop(&mut rng);
    src.extend(with_noise(&parked, 0.01, &mut rng));
    // The same scene scanned again: same surfaces, new noise.
    let mut dst = backdrop(&mut rng);
    dst.extend(with_noise(&parked, 0.01, &mut rng));
    let r = icp_flow(&src, &dst, DT_S, &FlowParams::default()).unwrap();
    assert_eq!(r.flow_m.len(), src.len());
    let worst = max_norm(&r.flow_m);
    assert!(worst < 0.01, "largest static flow {worst} m");
    // The fence is too long to be a vehicle and never enters a pair; the box and the car do and
    // match themselves.
    assert!(r.motions.iter().all(|m| m.kind == PairKind::Static));
    assert!(!r.motions.is_empty());
}

#[test]
fn car_faster_than_the_speed_bound_is_not_matched() {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 4);
    let pose = car_pose();
    // 6 m in 0.1 s = 60 m/s, far beyond max_speed_mps (20 m/s) plus the margin.
    let truth = car_motion(6.0, 0.0);
    let src = transformed(&pose, &l_car(CAR_POINTS, &mut rng));
    let dst = transformed(&(truth * pose), &l_car(CAR_POINTS, &mut rng));
    let r = icp_flow(&src, &dst, DT_S, &FlowParams::default()).unwrap();
    assert!(r.motions.is_empty(), "{:?}", r.motions);
    assert_eq!(max_norm(&r.flow_m), 0.0);
    // The same motion over 0.3 s (20 m/s) is within the bound and is found.
    let r = icp_flow(&src, &dst, 0.3, &FlowParams::default()).unwrap();
    assert_eq!(r.motions.len(), 1);
    assert_eq!(r.motions[0].kind, PairKind::Dynamic);
    assert!((r.motions[0].translation_m - 6.0).abs() < 0.05);
}

#[test]
fn small_mover_beyond_the_clustering_radius_is_matched_in_the_dynamic_stage() {
    // A 1 m x 0.6 m x 1.6 m box (a cyclist-sized object) moved 2.3 m: its two scans are 1.3 m
    // apart, farther than the clustering radius, so they are separate joint clusters.
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 1);
    let mut shape = Vec::new();
    for i in 0..10 {
        for k in 0..16 {
            shape.push([i as f32 * 0.1, 0.0, 0.1 * k as f32]);
            shape.push([0.0, i as f32 * 0.06, 0.1 * k as f32]);
        }
    }
    let shift = Isometry3::translation(2.3, 0.0, 0.0);
    let src = with_noise(&shape, 0.005, &mut rng);
    let dst = with_noise(&transformed(&shift, &shape), 0.005, &mut rng);
    let r = icp_flow(&src, &dst, DT_S, &FlowParams::default()).unwrap();
    assert_eq!(r.num_clusters, 2);
    assert_eq!(r.motions.len(), 1);
    let m = &r.motions[0];
    assert_eq!(
        (m.kind, m.source_cluster, m.target_cluster),
        (PairKind::Dynamic, 0, 1)
    );
    for f in &r.flow_m {
        assert!(
            (f[0] - 2.3).abs() < 0.03 && f[1].abs() < 0.03 && f[2].abs() < 0.03,
            "{f:?}"
        );
    }
}

#[test]
fn target_points_of_a_moving_car_get_its_velocity_and_the_backdrop_none() {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 5);
    let pose = car_pose();
    // 1.2 m forward in 0.1 s: 12 m/s along the 30 degree heading.
    let truth = car_motion(1.2, 0.0);
    let mut src = backdrop(&mut rng);
    let n_back = src.len();
    src.extend(transformed(&pose, &l_car(CAR_POINTS, &mut rng)));
    let mut dst = backdrop(&mut rng);
    dst.extend(transformed(&(truth * pose), &l_car(CAR_POINTS, &mut rng)));
    let r = icp_flow(&src, &dst, DT_S, &FlowParams::default()).unwrap();
    let v = target_velocities(&r, &dst, DT_S);
    assert_eq!(v.len(), dst.len());
    let (s, c) = 30f32.to_radians().sin_cos();
    for w in &v[n_back..] {
        assert!(
            // Horizontal only: the vertical part carries the ICP's roll/pitch noise (up to 5 cm
            // over the frame gap here), which is why discovery deskews in BEV.
            (w[0] - 12.0 * c).abs() < 0.3 && (w[1] - 12.0 * s).abs() < 0.3,
            "car point velocity {w:?}"
        );
    }
    let back = max_norm(&v[..n_back]);
    assert!(back < 0.1, "backdrop velocity {back} m/s");
    // An older frame's copy of the car, already on the source's time, is carried with it, and the
    // displacement carry_forward reports is the one it applied.
    let mut older: Vec<[f32; 3]> = src[n_back..].iter().take(50).copied().collect();
    let before = older.clone();
    let moved = carry_forward(&r, &src, &mut older, 0.5);
    for ((a, b), d) in before.iter().zip(&older).zip(&moved) {
        for k in 0..3 {
            assert!((b[k] - a[k] - d[k]).abs() < 1e-5);
        }
        assert!((d[0].hypot(d[1]) - 1.2).abs() < 0.05, "moved {d:?}");
    }
}

#[test]
fn same_input_gives_the_same_output_on_any_thread_count() {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 2);
    let pose = car_pose();
    let mut src = backdrop(&mut rng);
    src.extend(transformed(&pose, &l_car(CAR_POINTS, &mut rng)));
    let mut dst = backdrop(&mut rng);
    dst.extend(transformed(
        &(car_motion(1.0, 2.0) * pose),
        &l_car(CAR_POINTS, &mut rng),
    ));
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| icp_flow(&src, &dst, DT_S, &FlowParams::default()).unwrap())
    };
    let a = run(1);
    assert_eq!(a, run(2));
    assert_eq!(a, run(1));
}

#[test]
fn rejects_bad_parameters_and_time_gaps() {
    let pts = [[0.0f32; 3]; 4];
    let bad = FlowParams {
        cluster_eps_m: 0.0,
        ..FlowParams::default()
    };
    assert!(matches!(
        icp_flow(&pts, &pts, DT_S, &bad),
        Err(FlowError::InvalidParam(ParamError { ref key, .. })) if key == "cluster_eps_m"
    ));
    let bad = FlowParams {
        min_iou: 1.5,
        ..FlowParams::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(ParamError { ref key, .. }) if key == "min_iou"
    ));
    assert_eq!(
        icp_flow(&pts, &pts, f64::NAN, &FlowParams::default())
            .map(|_| ())
            .unwrap_err()
            .to_string(),
        FlowError::InvalidTimeGap(f64::NAN).to_string()
    );
    let nan = [[f32::NAN, 0.0, 0.0]];
    assert!(matches!(
        icp_flow(&nan, &pts, DT_S, &FlowParams::default()),
        Err(FlowError::Cluster(_))
    ));
}

#[test]
fn empty_frames_give_empty_flow() {
    let r = icp_flow(&[], &[], DT_S, &FlowParams::default()).unwrap();
    assert!(r.flow_m.is_empty() && r.motions.is_empty());
    let pts = l_car(CAR_POINTS, &mut ChaCha8Rng::seed_from_u64(SCENE_SEED));
    let r = icp_flow(&pts, &[], DT_S, &FlowParams::default()).unwrap();
    assert_eq!(r.flow_m.len(), pts.len());
    assert!(r.motions.is_empty());
}
