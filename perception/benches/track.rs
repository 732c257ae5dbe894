//! Criterion benchmark of one tracker update with 50 tracked vehicles (and 50 detections).
//!
//! Budget (DESIGN: tracker plus online refinement under 10 ms per frame with 50 objects); this
//! measures the tracker alone: prediction, 50 x 50 GIoU, assignment, updates and history.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rsu_perception::track::{Detection, Tracker, TrackerParams};
use std::hint::black_box;

/// Seed of the benchmark scene.
const SCENE_SEED: u64 = 50;
/// Vehicles in the scene.
const NUM_OBJECTS: usize = 50;
/// Frames run before the measured one (tracks confirmed, velocities settled).
const WARM_FRAMES: usize = 30;
/// 10 Hz.
const FRAME_NS: i64 = 100_000_000;

/// Detections of 50 vehicles on a 10 x 5 grid of 10 m cells, random velocities up to 10 m/s.
fn scene() -> Vec<Vec<Detection>> {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
    let noise = Normal::new(0.0, 0.1).expect("valid std");
    let objects: Vec<[f64; 4]> = (0..NUM_OBJECTS)
        .map(|i| {
            let speed = rng.gen_range(0.0..10.0);
            let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
            [
                -45.0 + 10.0 * (i % 10) as f64,
                -20.0 + 10.0 * (i / 10) as f64,
                speed * heading.cos(),
                speed * heading.sin(),
            ]
        })
        .collect();
    (0..=WARM_FRAMES)
        .map(|k| {
            let s = k as f64 * 0.1;
            objects
                .iter()
                .enumerate()
                .map(|(index, [x, y, vx, vy])| Detection {
                    centre_m: [
                        x + vx * s + noise.sample(&mut rng),
                        y + vy * s + noise.sample(&mut rng),
                        0.8,
                    ],
                    length_m: 4.5 + noise.sample(&mut rng),
                    width_m: 1.9,
                    height_m: 1.6,
                    yaw_rad: vy.atan2(*vx),
                    score: 0.8,
                    num_points: 300,
                    index,
                })
                .collect()
        })
        .collect()
}

fn bench_track(c: &mut Criterion) {
    let frames = scene();
    let mut warm = Tracker::new(TrackerParams::default()).expect("default params are valid");
    for (k, f) in frames[..WARM_FRAMES].iter().enumerate() {
        warm.update(k as i64 * FRAME_NS, f).expect("valid frame");
    }
    let last = &frames[WARM_FRAMES];
    let stamp_ns = WARM_FRAMES as i64 * FRAME_NS;
    let probe = warm.clone().update(stamp_ns, last).expect("valid frame");
    let matched = probe.iter().filter(|o| o.detection.is_some()).count();
    println!(
        "tracker: {} live tracks, {} confirmed outputs, {matched} matched in the measured frame",
        warm.num_tracks(),
        probe.len()
    );
    c.bench_function("tracker_update_50_objects", |b| {
        b.iter_batched(
            || warm.clone(),
            |mut t| {
                let out = t
                    .update(black_box(stamp_ns), black_box(last))
                    .expect("valid");
                // Checksum so nothing is optimised away.
                black_box(out.iter().map(|o| o.bbox.center_m[0]).sum::<f64>())
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench_track);
criterion_main!(benches);
