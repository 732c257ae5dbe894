//! Criterion benchmarks of refinement.
//!
//! - `track_and_online_refine_50_objects`: the tracker plus online refinement with 50 tracked
//!   vehicles (budget: 10 ms per frame; the tracker alone is about 0.8 ms). Each vehicle is a
//!   4.5 x 1.8 x 1.5 m box seen as an L (two sides and the roof) with range noise, ~400 points,
//!   moving at up to 10 m/s; tracks and aggregates are warmed up over 30 frames. Each track
//!   refits its box every `online_refit_every` (3) frames, in turn by track id:
//!   `.../frame_{0,1,2}` time each frame of one such cycle, and `.../cycle_mean` the mean per
//!   frame over the cycle.
//! - `offline_refine_20s_2_lidars`: offline refinement of a 20 s (200 frames) sequence of the
//!   default crossing (2 LiDARs), after discovery and tracking (which are not timed).
//!
//! `cargo bench -p rsu_perception --bench refine`.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rsu_perception::boxfit::FittedBox;
use rsu_perception::discovery::{DiscoveredObject, Discoverer, DiscoveryParams};
use rsu_perception::refine::{FrameObjects, OnlineRefiner, RefineParams, refine_offline};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator, site_sync_frame};
use rsu_perception::track::{Detection, Tracker, TrackerParams};

/// Seed of the synthetic scene.
const SCENE_SEED: u64 = 51;
/// Vehicles in the synthetic scene.
const NUM_OBJECTS: usize = 50;
/// Frames before the measured ones.
const WARM_FRAMES: usize = 30;
/// Measured frames: one refit cycle (`RefineParams::online_refit_every`; checked in
/// `bench_online`).
const CYCLE_FRAMES: usize = 3;
/// 10 Hz.
const FRAME_NS: i64 = 100_000_000;
/// Frames of the offline sequence (20 s).
const OFFLINE_FRAMES: usize = 200;

/// Points of a car at `(x, y, yaw)`: its -y side, its +x end and its roof, with 2 cm noise.
fn car_points(rng: &mut ChaCha8Rng, x: f64, y: f64, yaw: f64) -> Vec<[f32; 3]> {
    let noise = Normal::new(0.0, 0.02).expect("valid std");
    let (s, c) = yaw.sin_cos();
    let mut local = Vec::new();
    for i in 0..45 {
        for k in 0..4 {
            local.push([
                -2.25 + i as f64 * 0.1,
                -0.9 + noise.sample(rng),
                0.3 + k as f64 * 0.3,
            ]);
        }
    }
    for j in 0..18 {
        for k in 0..4 {
            local.push([
                2.25 + noise.sample(rng),
                -0.9 + j as f64 * 0.1,
                0.3 + k as f64 * 0.3,
            ]);
        }
    }
    for _ in 0..100 {
        local.push([rng.gen_range(-1.2..0.9), rng.gen_range(-0.8..0.8), 1.5]);
    }
    local
        .iter()
        .map(|p| {
            [
                (x + c * p[0] - s * p[1]) as f32,
                (y + s * p[0] + c * p[1]) as f32,
                p[2] as f32,
            ]
        })
        .collect()
}

fn synthetic_frames() -> Vec<Vec<DiscoveredObject>> {
    let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
    let objects: Vec<[f64; 4]> = (0..NUM_OBJECTS)
        .map(|i| {
            let speed = rng.gen_range(0.0..10.0);
            let heading = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
            [
                -45.0 + 10.0 * (i % 10) as f64,
                -20.0 + 10.0 * (i / 10) as f64,
                speed,
                heading,
            ]
        })
        .collect();
    (0..WARM_FRAMES + CYCLE_FRAMES)
        .map(|k| {
            let t = k as f64 * 0.1;
            objects
                .iter()
                .map(|[x, y, v, h]| {
                    let (cx, cy) = (x + v * h.cos() * t, y + v * h.sin() * t);
                    let points = car_points(&mut rng, cx, cy, *h);
                    DiscoveredObject {
                        fitted: FittedBox {
                            centre: [cx, cy, 0.75],
                            length_m: 4.5,
                            width_m: 1.8,
                            height_m: 1.5,
                            yaw: rsu_perception::track::wrap_half_pi(*h),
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
                })
                .collect()
        })
        .collect()
}

fn detections(objects: &[DiscoveredObject]) -> Vec<Detection> {
    objects
        .iter()
        .enumerate()
        .map(|(i, o)| Detection::from_discovered(o, i))
        .collect()
}

fn bench_online(c: &mut Criterion) {
    assert_eq!(
        RefineParams::default().online_refit_every as usize,
        CYCLE_FRAMES,
        "the measured cycle is one refit cycle"
    );
    let frames = synthetic_frames();
    let mut tracker = Tracker::new(TrackerParams::default()).expect("valid params");
    let mut online = OnlineRefiner::new(RefineParams::default()).expect("valid params");
    for (k, f) in frames[..WARM_FRAMES].iter().enumerate() {
        let out = tracker
            .update(k as i64 * FRAME_NS, &detections(f))
            .expect("valid frame");
        online.update(k as i64 * FRAME_NS, &out, f);
    }
    println!(
        "online refinement: {} live tracks, {} refined tracks before the measured frames",
        tracker.num_tracks(),
        online.num_tracks()
    );
    let measured: Vec<(i64, Vec<Detection>, &Vec<DiscoveredObject>)> = (WARM_FRAMES
        ..WARM_FRAMES + CYCLE_FRAMES)
        .map(|k| (k as i64 * FRAME_NS, detections(&frames[k]), &frames[k]))
        .collect();
    // The state before frame `j` of the cycle.
    let mut states = vec![(tracker.clone(), online.clone())];
    for (stamp_ns, dets, objects) in &measured[..CYCLE_FRAMES - 1] {
        let (mut t, mut r) = states[states.len() - 1].clone();
        let out = t.update(*stamp_ns, dets).expect("valid");
        r.update(*stamp_ns, &out, objects);
        states.push((t, r));
    }
    let mut group = c.benchmark_group("track_and_online_refine_50_objects");
    for (j, ((stamp_ns, dets, objects), state)) in measured.iter().zip(&states).enumerate() {
        group.bench_function(format!("frame_{j}"), |b| {
            b.iter_batched(
                || state.clone(),
                |(mut t, mut r)| {
                    let out = t
                        .update(black_box(*stamp_ns), black_box(dets))
                        .expect("valid");
                    let boxes = r.update(*stamp_ns, &out, black_box(objects));
                    black_box(boxes.iter().map(|b| b.centre_m[0]).sum::<f64>())
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.bench_function("cycle_mean", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let (mut t, mut r) = states[0].clone();
                let start = std::time::Instant::now();
                for (stamp_ns, dets, objects) in &measured {
                    let out = t
                        .update(black_box(*stamp_ns), black_box(dets))
                        .expect("valid");
                    let boxes = r.update(*stamp_ns, &out, black_box(objects));
                    black_box(boxes.len());
                }
                total += start.elapsed();
            }
            total / CYCLE_FRAMES as u32
        })
    });
    group.finish();
}

fn bench_offline(c: &mut Criterion) {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("simulator");
    let site = sim.site();
    let params = DiscoveryParams {
        roi_range_m: 60.0,
        window_frames: 1,
        ..DiscoveryParams::default()
    };
    let mut discoverer = Discoverer::new(params, site.sensors.len() as u32).expect("valid params");
    let mut tracker = Tracker::new(TrackerParams::default()).expect("valid params");
    let mut frames = Vec::with_capacity(OFFLINE_FRAMES);
    for _ in 0..OFFLINE_FRAMES {
        let f = site_sync_frame(&sim.next_frame(), &site);
        let (objects, _) = discoverer.process(&f);
        tracker
            .update(f.stamp_ns, &detections(&objects))
            .expect("valid frame");
        frames.push(FrameObjects {
            stamp_ns: f.stamp_ns,
            objects,
        });
    }
    let tracklets = tracker.finish();
    println!(
        "offline refinement: {} tracklets over {OFFLINE_FRAMES} frames",
        tracklets.len()
    );
    let params = RefineParams::default();
    let mut group = c.benchmark_group("offline");
    group.sample_size(10);
    group.bench_function("offline_refine_20s_2_lidars", |b| {
        b.iter(|| {
            let tracks = refine_offline(black_box(&tracklets), &frames, &params).expect("refines");
            black_box(tracks.iter().map(|t| t.boxes.len()).sum::<usize>())
        })
    });
    group.finish();
}

criterion_group!(benches, bench_online, bench_offline);
criterion_main!(benches);
