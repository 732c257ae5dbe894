//! ICP-Flow between two consecutive simulated frames of the default crossing (both LiDARs
//! aggregated in the site frame, ground removed with the simulator's labels).
//!
//! `cargo bench -p rsu_perception --bench flow`. Setup (simulation, ground removal) is outside
//! `b.iter`; the checksum (sum of flow magnitudes and the number of matched clusters) goes through
//! `black_box`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rsu_perception::cluster::{DbscanParams, dbscan};
use rsu_perception::flow::{FlowParams, icp_flow};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator};

/// Frames simulated before the measured pair (traffic has warmed up already; this only picks a
/// pair a little into the run).
const SKIP_FRAMES: usize = 5;

/// Non-ground points of one frame, site frame, and its stamp.
fn frame(sim: &mut Simulator) -> (i64, Vec<[f32; 3]>) {
    let site_from_sensor: Vec<_> = sim
        .site()
        .sensors
        .iter()
        .map(|s| s.site_from_sensor())
        .collect();
    let f = sim.next_frame();
    let mut xyz = Vec::new();
    for (sf, iso) in f.sensors.iter().zip(&site_from_sensor) {
        for (p, &ground) in sf.cloud.xyz.iter().zip(&sf.labels.ground) {
            if !ground {
                let q = iso * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                xyz.push([q.x as f32, q.y as f32, q.z as f32]);
            }
        }
    }
    (f.stamp_ns, xyz)
}

fn bench_flow(c: &mut Criterion) {
    let scenario = match Scenario::load(DEFAULT_SCENARIO) {
        Ok(s) => s,
        Err(e) => panic!("shipped scenario: {e}"),
    };
    let mut sim = match Simulator::new(scenario, DEFAULT_SEED) {
        Ok(s) => s,
        Err(e) => panic!("simulator: {e}"),
    };
    for _ in 0..SKIP_FRAMES {
        sim.next_frame();
    }
    let (t0, source) = frame(&mut sim);
    let (t1, target) = frame(&mut sim);
    let dt_s = (t1 - t0) as f64 * 1e-9;
    let params = FlowParams::default();
    let mut group = c.benchmark_group("icp_flow");
    group.sample_size(30);
    group.bench_function("crossing_2lidar_consecutive", |b| {
        b.iter(|| {
            let r = match icp_flow(black_box(&source), black_box(&target), dt_s, &params) {
                Ok(r) => r,
                Err(e) => panic!("flow: {e}"),
            };
            let sum: f64 = r
                .flow_m
                .iter()
                .map(|f| f64::from(f[0].abs() + f[1].abs() + f[2].abs()))
                .sum();
            black_box((sum, r.motions.len()))
        })
    });
    // The joint clustering alone, for the split of the figure above.
    let mut joint = source.clone();
    joint.extend_from_slice(&target);
    let db = DbscanParams {
        eps_m: params.cluster_eps_m,
        min_points: params.cluster_min_points,
    };
    group.bench_function("joint_dbscan_only", |b| {
        b.iter(|| match dbscan(black_box(&joint), None, &db, 1.0) {
            Ok(c) => black_box(c.num_clusters),
            Err(e) => panic!("dbscan: {e}"),
        })
    });
    group.finish();
}

criterion_group!(benches, bench_flow);
criterion_main!(benches);
