//! The MODEST persistence prior on the simulated default crossing, against the simulator's truth.
//!
//! A traversal is a time window (see `discovery::modest`): snapshots are single synchronized frames
//! (both LiDARs, every point, site frame) 3 s apart, and the frames scored come after the last
//! snapshot. The simulator labels every point with its track (0 = static scene), ground flag and
//! true velocity, so the share of moving-vehicle points marked ephemeral (wanted: high) and of
//! static non-ground points marked ephemeral (wanted: low) are measured directly.

use std::time::Instant;

use rsu_perception::discovery::modest::{PpParams, Traversals};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator};

/// Frames between snapshots: 3 s at the simulator's 10 Hz.
const SNAPSHOT_GAP_FRAMES: usize = 30;
/// Snapshot frames (T = 3 uses all, T = 2 the last two).
const SNAPSHOT_FRAMES: [usize; 3] = [0, SNAPSHOT_GAP_FRAMES, 2 * SNAPSHOT_GAP_FRAMES];
/// Frames scored: 3 s after the last snapshot, then every 0.5 s for 2 s.
const QUERY_FRAMES: [usize; 5] = [90, 95, 100, 105, 110];
/// A point on a vehicle moving faster than this is "moving", m/s.
const MOVING_MPS: f32 = 0.5;

/// One frame, all sensors aggregated in the site frame, with the per-point truth.
struct Frame {
    stamp_ns: i64,
    xyz: Vec<[f32; 3]>,
    track_id: Vec<u32>,
    ground: Vec<bool>,
    speed_mps: Vec<f32>,
    parked: Vec<bool>,
}

fn simulate(wanted: &[usize]) -> Vec<Frame> {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("valid scenario");
    let site_from_sensor: Vec<_> = sim
        .site()
        .sensors
        .iter()
        .map(|s| s.site_from_sensor())
        .collect();
    let last = wanted.iter().copied().max().unwrap_or(0);
    let mut out = Vec::new();
    for k in 0..=last {
        let f = sim.next_frame();
        if !wanted.contains(&k) {
            continue;
        }
        let parked_ids: Vec<u32> = f
            .objects
            .iter()
            .filter(|o| o.parked)
            .map(|o| o.track_id)
            .collect();
        let mut fr = Frame {
            stamp_ns: f.stamp_ns,
            xyz: Vec::new(),
            track_id: Vec::new(),
            ground: Vec::new(),
            speed_mps: Vec::new(),
            parked: Vec::new(),
        };
        for (sf, iso) in f.sensors.iter().zip(&site_from_sensor) {
            for (i, p) in sf.cloud.xyz.iter().enumerate() {
                let q = iso * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                fr.xyz.push([q.x as f32, q.y as f32, q.z as f32]);
                let id = sf.labels.track_id[i];
                fr.track_id.push(id);
                fr.ground.push(sf.labels.ground[i]);
                let v = sf.labels.velocity_mps[i];
                fr.speed_mps
                    .push((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
                fr.parked.push(id != 0 && parked_ids.contains(&id));
            }
        }
        out.push(fr);
    }
    out
}

/// Points of each class and how many of them were marked ephemeral.
#[derive(Debug, Default, Clone, Copy)]
struct Share {
    total: usize,
    ephemeral: usize,
}

impl Share {
    fn add(&mut self, ephemeral: bool) {
        self.total += 1;
        self.ephemeral += usize::from(ephemeral);
    }
    fn frac(&self) -> f64 {
        self.ephemeral as f64 / self.total.max(1) as f64
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct Shares {
    moving: Share,
    static_non_ground: Share,
    ground: Share,
    parked: Share,
    stopped_vehicle: Share,
}

fn shares(frames: &[&Frame], scores: &[Vec<f32>], max_pp: f32) -> Shares {
    let mut s = Shares::default();
    for (f, pp) in frames.iter().zip(scores) {
        for (i, &score) in pp.iter().enumerate() {
            let e = score <= max_pp;
            if f.track_id[i] == 0 {
                if f.ground[i] {
                    s.ground.add(e);
                } else {
                    s.static_non_ground.add(e);
                }
            } else if f.speed_mps[i] > MOVING_MPS {
                s.moving.add(e);
            } else if f.parked[i] {
                s.parked.add(e);
            } else {
                s.stopped_vehicle.add(e);
            }
        }
    }
    s
}

#[test]
fn ephemeral_mask_separates_moving_vehicles_from_static_scene() {
    let mut wanted: Vec<usize> = SNAPSHOT_FRAMES.to_vec();
    wanted.extend(QUERY_FRAMES);
    let frames = simulate(&wanted);
    let (snaps, queries) = frames.split_at(SNAPSHOT_FRAMES.len());
    let gap_s = (snaps[1].stamp_ns - snaps[0].stamp_ns) as f64 * 1e-9;
    assert!((gap_s - 3.0).abs() < 0.05, "snapshot gap {gap_s} s");
    let queries: Vec<&Frame> = queries.iter().collect();
    let params = PpParams::default();

    let mut results = Vec::new();
    for t in [2_usize, 3] {
        let chosen = &snaps[snaps.len() - t..];
        let tr = Traversals::new(chosen.iter().map(|f| f.xyz.clone()).collect(), &params)
            .expect("valid snapshots");
        assert_eq!(tr.traversal_count(), t);
        let t0 = Instant::now();
        let first = tr.pp_scores(&queries[0].xyz);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        println!(
            "T={t}: pp_scores on one 2-LiDAR frame: {} points in {ms:.1} ms ({} points per snapshot)",
            queries[0].xyz.len(),
            tr.snapshot_sizes()[0]
        );
        let mut scores = vec![first];
        scores.extend(queries[1..].iter().map(|f| tr.pp_scores(&f.xyz)));
        // The mask is the score against the default threshold.
        assert_eq!(
            tr.ephemeral_mask(&queries[0].xyz),
            scores[0]
                .iter()
                .map(|&p| p <= params.ephemeral_max_pp)
                .collect::<Vec<_>>()
        );
        for max_pp in [0.3_f32, 0.5, 0.7, 0.9] {
            let s = shares(&queries, &scores, max_pp);
            println!(
                "T={t} PP<={max_pp}: ephemeral share moving {:.3} (n={}), static non-ground {:.3} \
                 (n={}), ground {:.3} (n={}), parked {:.3} (n={}), stopped {:.3} (n={})",
                s.moving.frac(),
                s.moving.total,
                s.static_non_ground.frac(),
                s.static_non_ground.total,
                s.ground.frac(),
                s.ground.total,
                s.parked.frac(),
                s.parked.total,
                s.stopped_vehicle.frac(),
                s.stopped_vehicle.total,
            );
        }
        results.push((t, shares(&queries, &scores, params.ephemeral_max_pp)));
    }

    // Measured at the default threshold (0.7): T = 2 moving 0.935, static non-ground 0.007,
    // ground 0.070, parked 0.005; T = 3 moving 0.959, static non-ground 0.011, ground 0.087,
    // parked 0.010. The bounds leave room for small changes of the simulator.
    for (t, s) in &results {
        assert!(
            s.moving.total > 1000,
            "T={t}: too few moving points to judge"
        );
        assert!(
            s.static_non_ground.total > 10_000,
            "T={t}: too few static points"
        );
        assert!(
            s.moving.frac() > 0.9,
            "T={t}: moving {:.3}",
            s.moving.frac()
        );
        assert!(
            s.static_non_ground.frac() < 0.03,
            "T={t}: static non-ground {:.3}",
            s.static_non_ground.frac()
        );
        assert!(
            s.ground.frac() < 0.15,
            "T={t}: ground {:.3}",
            s.ground.frac()
        );
        assert!(
            s.parked.frac() < 0.05,
            "T={t}: parked {:.3}",
            s.parked.frac()
        );
    }
}
