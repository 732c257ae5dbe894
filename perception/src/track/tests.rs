//! Behaviour tests of the tracker.

use super::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::{FRAC_PI_2, PI};

/// Seed of the detection noise in the convergence and crossing tests.
const NOISE_SEED: u64 = 0x7ac_0001;
/// Seed of the random scene of the determinism test.
const SCENE_SEED: u64 = 0x7ac_0002;

/// 10 Hz.
const FRAME_NS: i64 = 100_000_000;
/// An arbitrary non-zero start stamp.
const T0_NS: i64 = 1_700_000_000_000_000_000;

fn det(x: f64, y: f64, yaw: f64, index: usize) -> Detection {
    Detection {
        centre_m: [x, y, 0.8],
        length_m: 4.5,
        width_m: 1.9,
        height_m: 1.6,
        yaw_rad: wrap_half_pi(yaw),
        score: 0.9,
        num_points: 200,
        index,
    }
}

fn stamp(k: i64) -> i64 {
    T0_NS + k * FRAME_NS
}

fn tracker() -> Tracker {
    Tracker::new(TrackerParams::default()).unwrap()
}

/// Distance between two headings modulo pi, radians in [0, pi/2].
fn mod_pi_dist(a: f64, b: f64) -> f64 {
    wrap_half_pi(a - b).abs()
}

#[test]
fn constant_velocity_target_velocity_converges_to_truth() {
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    let noise = Normal::new(0.0, 0.1).unwrap();
    let (vx, vy) = (8.0, -3.0);
    let mut t = tracker();
    let mut t_ns = T0_NS;
    let mut last = Vec::new();
    for k in 0..50 {
        // Uneven frame gaps, 80 to 120 ms.
        if k > 0 {
            t_ns += rng.gen_range(80_000_000..=120_000_000);
        }
        let s = (t_ns - T0_NS) as f64 / 1e9;
        let d = det(
            -20.0 + vx * s + noise.sample(&mut rng),
            10.0 + vy * s + noise.sample(&mut rng),
            f64::atan2(vy, vx),
            0,
        );
        last = t.update(t_ns, &[d]).unwrap();
        // Confirmed at the third hit, not before.
        assert_eq!(last.len(), usize::from(k >= 2), "frame {k}");
    }
    assert_eq!(last.len(), 1);
    let o = last[0];
    assert_eq!(
        (o.id, o.hits, o.age_frames, o.detection),
        (1, 50, 50, Some(0))
    );
    let [ex, ey, ez] = o.velocity_mps;
    assert!(
        (ex - vx).abs() < 0.3 && (ey - vy).abs() < 0.3 && ez.abs() < 0.1,
        "velocity {:?}",
        o.velocity_mps
    );
    assert!((o.bbox.length_m - 4.5).abs() < 0.05);
    assert!((o.score - 0.9).abs() < 1e-12);
}

#[test]
fn moving_target_heading_follows_velocity_and_history_agrees() {
    // Heading 2.78 rad; the detections only know it modulo pi (-0.36 rad).
    let (vx, vy) = (-8.0, 3.0);
    let heading = f64::atan2(vy, vx);
    let mut t = tracker();
    let mut last = Vec::new();
    for k in 0..30 {
        let s = k as f64 * 0.1;
        last = t
            .update(stamp(k), &[det(vx * s, vy * s, heading, 0)])
            .unwrap();
    }
    let o = last[0];
    assert!(o.heading_resolved);
    assert!(
        wrap_pi(o.bbox.yaw_rad - heading).abs() < 0.05,
        "yaw {}",
        o.bbox.yaw_rad
    );
    let tracklets = t.finish();
    assert_eq!(tracklets.len(), 1);
    assert_eq!(tracklets[0].entries.len(), 30);
    for e in &tracklets[0].entries {
        assert!(
            wrap_pi(e.bbox.yaw_rad - heading).abs() < 0.05,
            "entry at {} has yaw {}",
            e.stamp_ns,
            e.bbox.yaw_rad
        );
    }
}

#[test]
fn stationary_track_keeps_modulo_pi_yaw() {
    let mut t = tracker();
    let mut last = Vec::new();
    for k in 0..20 {
        // A parked car whose fitted yaw jitters around 1.2 rad.
        let yaw = 1.2 + if k % 2 == 0 { 0.03 } else { -0.03 };
        last = t.update(stamp(k), &[det(5.0, 5.0, yaw, 0)]).unwrap();
    }
    let o = last[0];
    assert!(!o.heading_resolved);
    assert!(o.bbox.yaw_rad > -FRAC_PI_2 && o.bbox.yaw_rad <= FRAC_PI_2);
    assert!((o.bbox.yaw_rad - 1.2).abs() < 0.03);
    assert!(o.velocity_mps[0].hypot(o.velocity_mps[1]) < 0.2);
}

#[test]
fn yaw_flip_of_detections_does_not_corrupt_state() {
    // True yaw just below pi/2, slowly moving (under the heading threshold). L-shape fitting
    // reports it alternately as 1.55 and as 1.59 - pi = -1.55: equal modulo pi, opposite as
    // numbers. Averaging those would turn the box by 90 degrees.
    let mut t = tracker();
    let mut last = Vec::new();
    for k in 0..40 {
        let y = 0.1 * k as f64;
        let yaw = if k % 2 == 0 { 1.55 } else { 1.59 - PI };
        last = t.update(stamp(k), &[det(3.0, y, yaw, 0)]).unwrap();
    }
    let o = last[0];
    assert!(!o.heading_resolved);
    assert!(
        mod_pi_dist(o.bbox.yaw_rad, 1.57) < 0.03,
        "yaw {}",
        o.bbox.yaw_rad
    );
    assert!((o.bbox.center_m[0] - 3.0).abs() < 0.05);
    assert!(
        (o.velocity_mps[1] - 1.0).abs() < 0.1,
        "{:?}",
        o.velocity_mps
    );
    assert!(o.velocity_mps[0].abs() < 0.1);
    assert!((o.bbox.length_m - 4.5).abs() < 0.05 && (o.bbox.width_m - 1.9).abs() < 0.05);
}

#[test]
fn two_crossing_targets_keep_their_ids() {
    // A drives along +x through the intersection centre at t = 3 s, B along +y at t = 3.8 s, so
    // their paths cross; near the crossing each track's predicted box is within the GIoU gate of
    // the other's detection, and the assignment must keep them apart.
    let mut rng = ChaCha8Rng::seed_from_u64(NOISE_SEED);
    let noise = Normal::new(0.0, 0.15).unwrap();
    let mut t = tracker();
    let mut ids: Option<(u32, u32)> = None;
    let mut cross_pairs_in_gate = 0;
    for k in 0..80 {
        let s = k as f64 * 0.1;
        let a = (-30.0 + 10.0 * s, 0.0);
        let b = (0.0, -30.4 + 8.0 * s);
        let da = det(
            a.0 + noise.sample(&mut rng),
            a.1 + noise.sample(&mut rng),
            0.0,
            0,
        );
        let db = det(
            b.0 + noise.sample(&mut rng),
            b.1 + noise.sample(&mut rng),
            FRAC_PI_2,
            1,
        );
        if giou::giou_3d(&da.rotated_box(), &db.rotated_box()) >= t.params().giou_threshold {
            cross_pairs_in_gate += 1;
        }
        // Alternate the input order: ids must not depend on it.
        let frame = if k % 2 == 0 {
            vec![da, db]
        } else {
            vec![db, da]
        };
        let out = t.update(stamp(k), &frame).unwrap();
        if k < 2 {
            assert!(out.is_empty());
            continue;
        }
        assert_eq!(out.len(), 2, "frame {k}");
        let id_of = |index: usize| {
            out.iter()
                .find(|o| o.detection == Some(index))
                .map(|o| o.id)
        };
        let (Some(ia), Some(ib)) = (id_of(0), id_of(1)) else {
            panic!("frame {k}: a target lost its detection: {out:?}");
        };
        match ids {
            None => ids = Some((ia, ib)),
            Some(expected) => assert_eq!((ia, ib), expected, "frame {k}"),
        }
    }
    // Near-miss guard: the scenario must actually bring the targets within each other's gate.
    assert!(
        cross_pairs_in_gate >= 5,
        "only {cross_pairs_in_gate} frames in gate"
    );
    assert_eq!(t.finish().len(), 2);
}

#[test]
fn missed_frames_within_max_age_keep_the_track_and_longer_gaps_end_it() {
    let mut t = tracker();
    let at = |k: i64| det(5.0 * 0.1 * k as f64, 2.0, 0.0, k as usize);
    let mut id = None;
    for k in 0..=30 {
        // Missing 11..=14 (four frames: the next hit is max_age_s = 0.5 s after the last), and
        // from 21 on until 26.
        let seen = !(11..=14).contains(&k) && !(21..=25).contains(&k);
        let frame: Vec<Detection> = if seen { vec![at(k)] } else { Vec::new() };
        let out = t.update(stamp(k), &frame).unwrap();
        match k {
            0 | 1 => assert!(out.is_empty()),
            2..=10 | 15..=20 => {
                assert_eq!(out.len(), 1, "frame {k}");
                assert_eq!(out[0].detection, Some(k as usize));
                assert_eq!(*id.get_or_insert(out[0].id), out[0].id, "frame {k}");
            }
            11..=14 | 21..=24 => {
                assert_eq!(out.len(), 1, "coasting at frame {k}");
                assert_eq!((out[0].id, out[0].detection), (1, None));
                assert!(out[0].score < 0.9 && out[0].score > 0.0);
            }
            // Unmatched 0.5 s after the last hit: deleted. The target's return starts a new,
            // still unconfirmed track.
            25..=27 => assert!(out.is_empty(), "frame {k}: {out:?}"),
            _ => assert_eq!(out[0].id, 2, "frame {k}"),
        }
    }
    let finished = t.drain_finished();
    assert_eq!(finished.len(), 1);
    let first = &finished[0];
    assert_eq!((first.id, first.hits), (1, 17));
    // Birth to the last hit (frame 20); the coasting tail 21..=24 is trimmed.
    assert_eq!(first.entries.len(), 21);
    assert_eq!(first.entries[20].stamp_ns, stamp(20));
    let gaps: Vec<usize> = (0..21)
        .filter(|&i| first.entries[i].detection.is_none())
        .collect();
    assert_eq!(gaps, [11, 12, 13, 14]);
    let rest = t.finish();
    assert_eq!(rest.iter().map(|t| t.id).collect::<Vec<_>>(), [2]);
}

/// A random scene: 20 targets with random velocities, 10 % dropped detections, a little clutter.
fn random_scene() -> Vec<Vec<Detection>> {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
    let noise = Normal::new(0.0, 0.1).unwrap();
    let targets: Vec<[f64; 4]> = (0..20)
        .map(|_| {
            [
                rng.gen_range(-40.0..40.0),
                rng.gen_range(-40.0..40.0),
                rng.gen_range(-10.0..10.0),
                rng.gen_range(-10.0..10.0),
            ]
        })
        .collect();
    (0..30)
        .map(|k| {
            let s = k as f64 * 0.1;
            let mut frame: Vec<Detection> = Vec::new();
            for [x, y, vx, vy] in &targets {
                if rng.gen_bool(0.9) {
                    let n = frame.len();
                    frame.push(det(
                        x + vx * s + noise.sample(&mut rng),
                        y + vy * s + noise.sample(&mut rng),
                        vy.atan2(*vx),
                        n,
                    ));
                }
            }
            for _ in 0..rng.gen_range(0..3) {
                let n = frame.len();
                frame.push(det(
                    rng.gen_range(-50.0..50.0),
                    rng.gen_range(-50.0..50.0),
                    0.3,
                    n,
                ));
            }
            frame
        })
        .collect()
}

fn run(frames: &[Vec<Detection>]) -> (Vec<Vec<TrackOutput>>, Vec<Tracklet>) {
    let mut t = tracker();
    let outs = frames
        .iter()
        .enumerate()
        .map(|(k, f)| t.update(stamp(k as i64), f).unwrap())
        .collect();
    (outs, t.finish())
}

#[test]
fn identical_input_gives_identical_output_and_permutation_keeps_ids() {
    let frames = random_scene();
    let first = run(&frames);
    assert_eq!(first, run(&frames));
    // Shuffle each frame's slice (indices stay attached to their detections): same result.
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
    let shuffled: Vec<Vec<Detection>> = frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            f.shuffle(&mut rng);
            f
        })
        .collect();
    assert_eq!(first, run(&shuffled));
    // Near-miss guard: the scene produced real tracks.
    assert!(first.1.len() >= 15, "only {} tracklets", first.1.len());
}

#[test]
fn new_tracks_get_ids_from_one_in_canonical_order() {
    let mut t = Tracker::new(TrackerParams {
        min_hits: 1,
        ..TrackerParams::default()
    })
    .unwrap();
    let out = t
        .update(stamp(0), &[det(10.0, 0.0, 0.0, 0), det(-10.0, 0.0, 0.0, 1)])
        .unwrap();
    let pairs: Vec<(u32, Option<usize>)> = out.iter().map(|o| (o.id, o.detection)).collect();
    assert_eq!(pairs, [(1, Some(1)), (2, Some(0))]);
}

#[test]
fn bad_frames_are_rejected_and_leave_the_state_unchanged() {
    let mut t = tracker();
    t.update(stamp(1), &[det(0.0, 0.0, 0.0, 0)]).unwrap();
    assert!(matches!(
        t.update(stamp(1), &[]),
        Err(TrackError::StampNotIncreasing { .. })
    ));
    let mut bad = det(1.0, 0.0, 0.0, 7);
    bad.width_m = 0.0;
    assert_eq!(
        t.update(stamp(2), &[det(0.0, 0.0, 0.0, 0), bad]),
        Err(TrackError::InvalidDetection {
            position: 1,
            index: 7,
            reason: "an extent is not positive"
        })
    );
    bad.width_m = 1.0;
    bad.centre_m[0] = f64::NAN;
    assert!(t.update(stamp(2), &[bad]).is_err());
    assert_eq!(t.num_tracks(), 1);
    // The rejected stamp was not consumed.
    assert!(t.update(stamp(2), &[det(0.0, 0.0, 0.0, 0)]).is_ok());
}

#[test]
fn invalid_params_name_the_key() {
    let err = Tracker::new(TrackerParams {
        min_hits: 0,
        ..TrackerParams::default()
    })
    .unwrap_err();
    assert!(matches!(
        err,
        TrackError::InvalidParam(ParamError { ref key, .. }) if key == "min_hits"
    ));
    let mut params = TrackerParams::default();
    params.measurement.yaw_rad = 0.0;
    let err = Tracker::new(params).unwrap_err();
    assert!(err.to_string().contains("measurement.yaw_rad"), "{err}");
}

#[test]
fn params_deserialize_with_defaults_and_reject_unknown_keys() {
    let p: TrackerParams = serde_json::from_str(r#"{"max_age_s": 1.0}"#).unwrap();
    assert_eq!(p.max_age_s, 1.0);
    assert_eq!(p.min_hits, TrackerParams::default().min_hits);
    assert!(serde_json::from_str::<TrackerParams>(r#"{"max_age": 1.0}"#).is_err());
}
