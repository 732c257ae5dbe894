//! Object discovery per frame on the default simulated crossing (2 Ouster OS1-64 1024 x 10 Hz):
//! ROI, ground model update and classification, window aggregation, multi-scale clustering,
//! box fitting, the filters and the score, for 1- and 3-frame windows.
//!
//! `cargo bench -p rsu_perception --bench discovery`. The frames are simulated and moved into the
//! site frame before timing; the ground model is learned over a warm-up; each iteration processes
//! the next frame of a 40-frame loop (the stream a live node sees). The checksum (objects found)
//! goes through `black_box`.
//!
//! `ground_model_crossing/update_and_rebuild`: the ground model's update with the surface rebuilt
//! on every frame (`surface_every_frames` 1; by default a live node rebuilds it every 10th frame,
//! so this is the extra latency of those frames), on the same stream's ROI (50 m), as
//! `Discoverer::learn_ground` runs it.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rsu_perception::discovery::{Discoverer, DiscoveryParams, SyncFrame};
use rsu_perception::ground::GroundParams;
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator, site_sync_frame};

/// Frames simulated for the loop, and for the ground warm-up before it.
const LOOP_FRAMES: usize = 40;
const WARMUP_FRAMES: usize = 30;

fn site_frames(n: usize) -> Vec<SyncFrame> {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("simulator");
    let site = sim.site();
    (0..n)
        .map(|_| site_sync_frame(&sim.next_frame(), &site))
        .collect()
}

fn bench_discovery(c: &mut Criterion) {
    let frames = site_frames(WARMUP_FRAMES + LOOP_FRAMES);
    let (warmup, stream) = frames.split_at(WARMUP_FRAMES);
    let mut group = c.benchmark_group("discovery_crossing_2x64x1024");
    group.sample_size(40);
    for window_frames in [1_usize, 3] {
        let params = DiscoveryParams {
            roi_range_m: 50.0,
            window_frames,
            ..DiscoveryParams::default()
        };
        let mut d = Discoverer::new(params, 2).expect("valid params");
        for f in warmup {
            d.process(f);
        }
        let mut k = 0_usize;
        group.bench_function(format!("multiscale_{window_frames}f"), |b| {
            b.iter(|| {
                let (objects, _) = d.process(&stream[k % stream.len()]);
                k += 1;
                black_box(objects.len())
            })
        });
    }
    group.finish();

    let mut d = Discoverer::new(
        DiscoveryParams {
            roi_range_m: 50.0,
            ground: GroundParams {
                surface_every_frames: 1,
                ..GroundParams::default()
            },
            ..DiscoveryParams::default()
        },
        2,
    )
    .expect("valid params");
    for f in warmup {
        d.learn_ground(f);
    }
    let mut group = c.benchmark_group("ground_model_crossing");
    let mut k = 0_usize;
    group.bench_function("update_and_rebuild", |b| {
        b.iter(|| {
            d.learn_ground(&stream[k % stream.len()]);
            k += 1;
            black_box(d.ground().is_learned())
        })
    });
    group.finish();
}

criterion_group!(benches, bench_discovery);
criterion_main!(benches);
