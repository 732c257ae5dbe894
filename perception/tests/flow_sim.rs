//! ICP-Flow on the simulated default crossing, scored against the simulator's per-point truth.
//!
//! The simulator knows every point's true velocity; the truth of a source point's flow is
//! `velocity * dt` (first order: turning objects move along arcs, see `flow::eval`). Ground is
//! removed with the simulator's own ground labels, so the test isolates the flow from the ground
//! model. Both LiDARs of a frame are aggregated in the site frame.

use std::time::Instant;

use rsu_perception::flow::eval::{EpeAccumulator, EpeStats};
use rsu_perception::flow::{FlowParams, PairKind, icp_flow};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator};

/// Frames simulated (100 ms each): 2.5 s of the crossing, 24 flow pairs.
const FRAMES: usize = 25;

/// One frame's non-ground points of every sensor in the site frame, with their true velocity.
struct Frame {
    stamp_ns: i64,
    xyz: Vec<[f32; 3]>,
    velocity_mps: Vec<[f32; 3]>,
}

fn simulate(frames: usize) -> Vec<Frame> {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("valid scenario");
    let site_from_sensor: Vec<_> = sim
        .site()
        .sensors
        .iter()
        .map(|s| s.site_from_sensor())
        .collect();
    (0..frames)
        .map(|_| {
            let f = sim.next_frame();
            let mut xyz = Vec::new();
            let mut velocity_mps = Vec::new();
            for (sf, iso) in f.sensors.iter().zip(&site_from_sensor) {
                for (i, p) in sf.cloud.xyz.iter().enumerate() {
                    if sf.labels.ground[i] {
                        continue;
                    }
                    let q = iso * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    xyz.push([q.x as f32, q.y as f32, q.z as f32]);
                    velocity_mps.push(sf.labels.velocity_mps[i]);
                }
            }
            Frame {
                stamp_ns: f.stamp_ns,
                xyz,
                velocity_mps,
            }
        })
        .collect()
}

/// EPE of ICP-Flow between every pair of consecutive frames, with where the dynamic points ended up.
#[derive(Debug)]
struct Run {
    stats: EpeStats,
    mean_flow_ms: f64,
    /// Dynamic points (true speed > 0.5 m/s) left as DBSCAN noise, in an unmatched cluster, in a
    /// matched one.
    dynamic_noise: usize,
    dynamic_unmatched: usize,
    dynamic_matched: usize,
    static_pairs: usize,
    dynamic_pairs: usize,
}

fn run(frames: &[Frame], params: &FlowParams) -> Run {
    let mut acc = EpeAccumulator::default();
    let mut total_ms = 0.0;
    let (mut dynamic_noise, mut dynamic_unmatched, mut dynamic_matched) = (0, 0, 0);
    let (mut static_pairs, mut dynamic_pairs) = (0, 0);
    for w in frames.windows(2) {
        let dt_s = (w[1].stamp_ns - w[0].stamp_ns) as f64 * 1e-9;
        let t0 = Instant::now();
        let r = icp_flow(&w[0].xyz, &w[1].xyz, dt_s, params).expect("valid input");
        total_ms += t0.elapsed().as_secs_f64() * 1e3;
        acc.add_frame(&r.flow_m, &w[0].velocity_mps, dt_s)
            .expect("truth aligned with the source points");
        for m in &r.motions {
            match m.kind {
                PairKind::Static => static_pairs += 1,
                PairKind::Dynamic => dynamic_pairs += 1,
            }
        }
        for (v, &c) in w[0].velocity_mps.iter().zip(&r.source_cluster) {
            if v.iter().map(|x| x * x).sum::<f32>().sqrt()
                <= rsu_perception::flow::eval::DYNAMIC_SPEED_MPS
            {
                continue;
            }
            match u32::try_from(c) {
                Err(_) => dynamic_noise += 1,
                Ok(c) if r.motion_of(c).is_none() => dynamic_unmatched += 1,
                Ok(_) => dynamic_matched += 1,
            }
        }
    }
    Run {
        stats: acc.stats(),
        mean_flow_ms: total_ms / (frames.len() - 1) as f64,
        dynamic_noise,
        dynamic_unmatched,
        dynamic_matched,
        static_pairs,
        dynamic_pairs,
    }
}

fn print(name: &str, r: &Run) {
    let s = &r.stats;
    println!(
        "{name}: dynamic EPE {:.4} m over {} points ({:.1}% < 0.1 m), static EPE {:.5} m over {} \
         points ({:.2}% < 0.1 m); dynamic points: {} noise, {} unmatched, {} matched; accepted \
         pairs: {} static, {} dynamic; {:.1} ms per flow (this build, this machine's load)",
        s.mean_epe_dynamic_m,
        s.dynamic_points,
        100.0 * s.dynamic_accurate_share,
        s.mean_epe_static_m,
        s.static_points,
        100.0 * s.static_accurate_share,
        r.dynamic_noise,
        r.dynamic_unmatched,
        r.dynamic_matched,
        r.static_pairs,
        r.dynamic_pairs,
        r.mean_flow_ms,
    );
}

#[test]
fn flow_on_the_default_crossing_meets_the_epe_targets() {
    let frames = simulate(FRAMES);
    let r = run(&frames, &FlowParams::default());
    print("default crossing, 24 frame pairs", &r);
    let s = r.stats;
    // Enough movers that the figures mean something (cars, a truck, cyclists, pedestrians).
    assert!(
        s.dynamic_points > 20_000,
        "{} dynamic points",
        s.dynamic_points
    );
    // Targets of the issue: < 0.10 m dynamic, < 0.02 m static. Measured: 0.088 m and 0.0005 m,
    // 83% of dynamic points within 0.1 m.
    assert!(
        s.mean_epe_dynamic_m < 0.10,
        "dynamic EPE {}",
        s.mean_epe_dynamic_m
    );
    assert!(
        s.mean_epe_static_m < 0.002,
        "static EPE {}",
        s.mean_epe_static_m
    );
    assert!(
        s.dynamic_accurate_share > 0.80,
        "accurate share {}",
        s.dynamic_accurate_share
    );
    assert!(
        s.static_accurate_share > 0.99,
        "static accurate share {}",
        s.static_accurate_share
    );
}

/// The measurement behind the default `cluster_eps_m` (slow: three full runs).
/// `cargo test -p rsu_perception --test flow_sim -- --ignored --nocapture`
#[test]
#[ignore = "parameter study, about 20 s"]
fn default_cluster_radius_beats_smaller_and_larger_radii() {
    let frames = simulate(FRAMES);
    let d = FlowParams::default();
    let mut epe = Vec::new();
    for eps_m in [0.5f32, 0.7, d.cluster_eps_m, 1.5] {
        let r = run(
            &frames,
            &FlowParams {
                cluster_eps_m: eps_m,
                ..d
            },
        );
        print(&format!("cluster_eps_m {eps_m}"), &r);
        epe.push((eps_m, r.stats.mean_epe_dynamic_m));
    }
    let best = epe.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map(|e| e.0);
    assert_eq!(best, Some(d.cluster_eps_m), "{epe:?}");
}
