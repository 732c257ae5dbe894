//! L-shape fitting tests in the spirit of Autoware's shape-estimation test: synthetic L-shapes at
//! several rotations, dimensions within 10 %, yaw within 1 degree when both sides are visible.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seed of the point jitter on synthetic L-shapes.
const LSHAPE_SEED: u64 = 0x15_4a9e;

/// Difference of two headings modulo pi, in [0, pi/2].
fn yaw_err(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

/// Points on the two sides of a `l x w` box (heading `yaw`, centre `c`) that face one sensor,
/// z uniform in `[0.3, h]`, with +-2 cm jitter across the faces.
fn l_shape(
    rng: &mut ChaCha8Rng,
    c: [f64; 2],
    l: f64,
    w: f64,
    h: f64,
    yaw: f64,
    n: usize,
) -> Vec<[f32; 3]> {
    outline(rng, c, [l, w, h], yaw, n, 2)
}

/// Points on `sides` (2: an L-shape, 4: all around, as several RSU LiDARs see it) vertical faces.
fn outline(
    rng: &mut ChaCha8Rng,
    c: [f64; 2],
    lwh: [f64; 3],
    yaw: f64,
    n: usize,
    sides: usize,
) -> Vec<[f32; 3]> {
    let [l, w, h] = lwh;
    let (s, co) = yaw.sin_cos();
    (0..n)
        .map(|i| {
            let jitter = rng.gen_range(-0.02..0.02);
            let along_l = rng.gen_range(-l / 2.0..l / 2.0);
            let along_w = rng.gen_range(-w / 2.0..w / 2.0);
            let (u, v) = match i % sides {
                0 => (along_l, -w / 2.0 + jitter),
                1 => (-l / 2.0 + jitter, along_w),
                2 => (along_l, w / 2.0 + jitter),
                _ => (l / 2.0 + jitter, along_w),
            };
            let z = rng.gen_range(0.3..h);
            [
                (c[0] + co * u - s * v) as f32,
                (c[1] + s * u + co * v) as f32,
                z as f32,
            ]
        })
        .collect()
}

fn idx(n: usize) -> Vec<u32> {
    (0..n as u32).collect()
}

#[test]
fn l_shapes_at_several_rotations_fit_within_ten_percent_and_one_degree() {
    let mut rng = ChaCha8Rng::seed_from_u64(LSHAPE_SEED);
    let (l, w, h) = (4.6, 1.9, 1.6);
    for criterion in [Criterion::Closeness, Criterion::Variance] {
        for yaw_deg in [-80.0f64, -45.0, -20.0, 0.0, 7.3, 30.0, 45.0, 60.0, 89.0] {
            let yaw = yaw_deg.to_radians();
            let c = [25.0, -12.0];
            let xyz = l_shape(&mut rng, c, l, w, h, yaw, 500);
            let params = LShapeParams {
                criterion,
                ..Default::default()
            };
            let b = fit_l_shape(&xyz, &idx(xyz.len()), Some(0.0), &params).unwrap();
            let ctx = format!("{criterion:?} at {yaw_deg} deg: {b:?}");
            assert!((b.length_m - l).abs() <= 0.1 * l, "length {ctx}");
            assert!((b.width_m - w).abs() <= 0.1 * w, "width {ctx}");
            assert!((b.height_m - h).abs() <= 0.1 * h, "height {ctx}");
            assert!(yaw_err(b.yaw, yaw) <= 1f64.to_radians(), "yaw {ctx}");
            assert!(b.yaw > -FRAC_PI_2 && b.yaw <= FRAC_PI_2, "yaw range {ctx}");
            let centre_err = ((b.centre[0] - c[0]).powi(2) + (b.centre[1] - c[1]).powi(2)).sqrt();
            assert!(centre_err < 0.1, "centre {ctx}");
            assert!(b.length_m >= b.width_m);
        }
    }
}

#[test]
fn area_criterion_fits_four_sided_outlines_but_not_bare_l_shapes() {
    // The convex hull of a bare L-shape is a right triangle; its bounding rectangles along a leg and
    // along the hypotenuse have the same area, so the area criterion is ambiguous there (Zhang et al.
    // report it as the weakest). With all four sides seen (several RSU LiDARs) it is exact.
    let mut rng = ChaCha8Rng::seed_from_u64(LSHAPE_SEED ^ 3);
    let (l, w, h) = (4.6, 1.9, 1.6);
    let params = LShapeParams {
        criterion: Criterion::Area,
        ..Default::default()
    };
    for yaw_deg in [-80.0f64, -45.0, -20.0, 0.0, 7.3, 30.0, 45.0, 60.0, 89.0] {
        let yaw = yaw_deg.to_radians();
        let xyz = outline(&mut rng, [-7.0, 30.0], [l, w, h], yaw, 600, 4);
        let b = fit_l_shape(&xyz, &idx(xyz.len()), Some(0.0), &params).unwrap();
        assert!(
            (b.length_m - l).abs() <= 0.1 * l && (b.width_m - w).abs() <= 0.1 * w,
            "{yaw_deg}: {b:?}"
        );
        assert!(yaw_err(b.yaw, yaw) <= 1f64.to_radians(), "{yaw_deg}: {b:?}");
    }
    let bare = l_shape(&mut rng, [0.0, 0.0], l, w, h, 10f64.to_radians(), 500);
    let b = fit_l_shape(&bare, &idx(500), Some(0.0), &params).unwrap();
    let area = b.length_m * b.width_m;
    assert!(
        (area - l * w).abs() < 0.05 * l * w,
        "area is near l*w whichever side it aligned with: {b:?}"
    );
}

#[test]
fn height_starts_at_given_ground_and_centre_z_is_mid_height() {
    let mut rng = ChaCha8Rng::seed_from_u64(LSHAPE_SEED ^ 1);
    let xyz = l_shape(&mut rng, [0.0, 0.0], 4.0, 1.8, 1.5, 0.3, 200);
    let top = xyz
        .iter()
        .map(|p| f64::from(p[2]))
        .fold(f64::NEG_INFINITY, f64::max);
    let low = xyz
        .iter()
        .map(|p| f64::from(p[2]))
        .fold(f64::INFINITY, f64::min);
    let with_ground = fit_l_shape(&xyz, &idx(200), Some(-0.1), &LShapeParams::default()).unwrap();
    assert!((with_ground.height_m - (top + 0.1)).abs() < 1e-9);
    assert!((with_ground.centre[2] - (top - 0.1) / 2.0).abs() < 1e-9);
    let default_ground = fit_l_shape(&xyz, &idx(200), None, &LShapeParams::default()).unwrap();
    assert!((default_ground.height_m - (top - low)).abs() < 1e-9);
    assert!((default_ground.centre[2] - (top + low) / 2.0).abs() < 1e-9);
}

#[test]
fn length_is_the_longer_side_whatever_the_search_axis() {
    // A box whose long side is along y: the search finds theta = 0 with e2 the long axis.
    let mut xyz = Vec::new();
    for i in 0..50 {
        xyz.push([0.0, i as f32 * 0.1, 1.0]);
        xyz.push([i as f32 * 0.04, 0.0, 1.0]);
    }
    let b = fit_l_shape(&xyz, &idx(xyz.len()), Some(0.0), &LShapeParams::default()).unwrap();
    assert!((b.length_m - 4.9).abs() < 1e-6, "{b:?}");
    assert!((b.width_m - 1.96).abs() < 1e-6, "{b:?}");
    assert!(yaw_err(b.yaw, FRAC_PI_2) < 1e-9, "{b:?}");
}

#[test]
fn coarser_angle_step_still_brackets_the_true_heading() {
    let mut rng = ChaCha8Rng::seed_from_u64(LSHAPE_SEED ^ 2);
    let yaw = 33.0f64.to_radians();
    let xyz = l_shape(&mut rng, [5.0, 5.0], 4.5, 1.8, 1.5, yaw, 400);
    let params = LShapeParams {
        criterion: Criterion::Closeness,
        angle_step_rad: 5f64.to_radians(),
        ..Default::default()
    };
    let b = fit_l_shape(&xyz, &idx(400), None, &params).unwrap();
    assert!(yaw_err(b.yaw, yaw) <= 2.5f64.to_radians() + 1e-9, "{b:?}");
}

#[test]
fn rejects_bad_input_with_typed_errors() {
    let xyz = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [f32::NAN, 1.0, 0.0]];
    let p = LShapeParams::default();
    assert_eq!(
        fit_l_shape(&xyz, &[0, 1], None, &p),
        Err(BoxFitError::TooFewPoints(2))
    );
    assert_eq!(
        fit_l_shape(&xyz, &[0, 1, 2], None, &p),
        Err(BoxFitError::NonFinitePoint { index: 2 })
    );
    assert_eq!(
        fit_l_shape(&xyz, &[0, 1, 9], None, &p),
        Err(BoxFitError::IndexOutOfRange { index: 9, len: 3 })
    );
    let zero = LShapeParams {
        angle_step_rad: 0.0,
        ..p
    };
    assert_eq!(
        fit_l_shape(&xyz, &[0, 1, 2], None, &zero),
        Err(BoxFitError::InvalidAngleStep(0.0))
    );
    assert_eq!(
        fit_l_shape(&xyz, &[0, 1, 1], Some(f64::NAN), &p).map_err(|e| e.to_string()),
        Err("ground height must be finite, got NaN".to_string())
    );
}
