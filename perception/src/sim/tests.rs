//! Behaviour tests of the simulator: determinism, ground truth consistency, occlusion, counts.

use super::*;
use geom::Shape;
use scenario::StaticSpec;

/// The GT box of `o` as a shape.
fn gt_shape(o: &ObjectState) -> Shape {
    Shape::oriented_box(
        o.center_m.map(|v| v as f32),
        o.size_lwh_m.map(|v| v as f32),
        o.yaw_rad as f32,
    )
}

/// Seed of these tests.
const TEST_SEED: u64 = 7;

fn crossing() -> Scenario {
    Scenario::load("crossing").unwrap()
}

/// The crossing with exact sensors (no noise, no dropout), for oracle comparisons.
fn exact_crossing() -> Scenario {
    let mut s = crossing();
    for sensor in &mut s.sensors {
        sensor.range_noise_m = Some(0.0);
        sensor.dropout = Some(0.0);
    }
    s
}

fn site_point(rig: &Rig, p: [f32; 3]) -> [f32; 3] {
    let q = mat_vec(&rig.rot, p);
    [
        q[0] + rig.origin[0],
        q[1] + rig.origin[1],
        q[2] + rig.origin[2],
    ]
}

#[test]
fn same_seed_gives_identical_frames_regardless_of_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Simulator::new(crossing(), TEST_SEED).unwrap();
            (0..3).map(|_| sim.next_frame()).collect::<Vec<_>>()
        })
    };
    let a = run(1);
    let b = run(2);
    assert_eq!(a, b);
    let mut other = Simulator::new(crossing(), TEST_SEED + 1).unwrap();
    let c = other.next_frame();
    assert_ne!(
        a[0].sensors[0].cloud, c.sensors[0].cloud,
        "a different seed must change the noise"
    );
}

#[test]
fn every_object_point_lies_in_its_gt_box_at_the_frame_stamp() {
    let mut sim = Simulator::new(crossing(), TEST_SEED).unwrap();
    let mut checked = 0usize;
    let mut moving_checked = 0usize;
    for _ in 0..5 {
        let f = sim.next_frame();
        for (sf, rig) in f.sensors.iter().zip(&sim.rigs) {
            for i in 0..sf.cloud.len() {
                let tid = sf.labels.track_id[i];
                if tid == 0 {
                    continue;
                }
                let o = f.objects.iter().find(|o| o.track_id == tid).unwrap();
                let p = site_point(rig, sf.cloud.xyz[i]);
                // Undo the motion during the sweep: the box is at the frame stamp.
                let dt = sf.cloud.time_offset_ns[i] as f64 * 1e-9 + rig.rel_offset_s as f64;
                let q = [0, 1, 2].map(|k| p[k] - (o.velocity_mps[k] * dt) as f32);
                assert!(
                    gt_shape(o).contains(q, 0.12),
                    "track {tid} ({:?}) point {q:?} outside {o:?}",
                    o.kind
                );
                checked += 1;
                if o.velocity_mps[0].hypot(o.velocity_mps[1]) > 2.0 {
                    moving_checked += 1;
                }
            }
        }
    }
    assert!(checked > 1000, "too few object points: {checked}");
    assert!(
        moving_checked > 100,
        "too few points on moving objects: {moving_checked}"
    );
}

#[test]
fn no_point_lies_behind_a_nearer_surface_and_no_return_is_missed() {
    let mut sim = Simulator::new(exact_crossing(), TEST_SEED).unwrap();
    for _ in 0..2 {
        let f = sim.next_frame();
        let prims = sim.frame_prims(&f.objects);
        for (sf, rig) in f.sensors.iter().zip(&sim.rigs) {
            let p = &rig.pattern;
            let mut expected = 0usize;
            let mut got = vec![None; p.rows * p.cols];
            for i in 0..sf.cloud.len() {
                let x = sf.cloud.xyz[i];
                got[sf.column[i] as usize * p.rows + sf.cloud.ring[i] as usize] =
                    Some((x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt());
            }
            for col in 0..p.cols {
                for row in 0..p.rows {
                    let idx = col * p.rows + row;
                    let dt = p.time_offset_ns(row, col) as f32 * 1e-9 + rig.rel_offset_s;
                    let oracle = brute_force_range(
                        &prims,
                        &sim.ground,
                        rig.origin,
                        rig.dirs_site[idx],
                        dt,
                        p.max_range_m,
                    )
                    .filter(|&r| r >= p.min_range_m);
                    match (oracle, got[idx]) {
                        (Some(a), Some(b)) => {
                            expected += 1;
                            assert!(
                                (a - b).abs() < 2e-3,
                                "ray ({row}, {col}): nearest surface {a} m, point at {b} m"
                            );
                        }
                        (None, None) => {}
                        (a, b) => panic!(
                            "ray ({row}, {col}) of {}: oracle {a:?}, simulator {b:?}",
                            sf.sensor
                        ),
                    }
                }
            }
            assert_eq!(expected, sf.cloud.len());
        }
    }
}

#[test]
fn crossing_frame_has_realistic_counts_and_consistent_num_pts() {
    let mut sim = Simulator::new(crossing(), TEST_SEED).unwrap();
    let f = sim.next_frame();
    assert_eq!(f.sensors.len(), 2);
    let mut labelled = 0u32;
    for sf in &f.sensors {
        sf.cloud.validate().unwrap();
        let n = sf.cloud.len();
        assert_eq!((sf.rows, sf.cols), (64, 1024));
        assert!(n > 25_000 && n < 64 * 1024, "{}: {n} points", sf.sensor);
        let ground = sf.labels.ground.iter().filter(|&&g| g).count();
        assert!(
            ground > n / 3,
            "{}: only {ground} ground points of {n}",
            sf.sensor
        );
        assert!(
            sf.cloud
                .time_offset_ns
                .iter()
                .all(|&t| t < SWEEP_PERIOD_NS as u32)
        );
        assert!(sf.cloud.xyz.iter().all(|p| p.iter().all(|v| v.is_finite())));
        labelled += sf.labels.track_id.iter().filter(|&&t| t != 0).count() as u32;
        for (k, g) in sf.labels.ground.iter().enumerate() {
            if *g {
                assert_eq!(sf.labels.track_id[k], 0);
            }
        }
    }
    assert_eq!(f.objects.iter().map(|o| o.num_pts).sum::<u32>(), labelled);
    let visible = f.objects.iter().filter(|o| o.num_pts >= 10).count();
    assert!(
        visible >= 5,
        "only {visible} visible objects of {}",
        f.objects.len()
    );
    assert!(f.objects.windows(2).all(|w| w[0].track_id < w[1].track_id));
    assert!(f.objects.iter().any(|o| o.parked && o.num_pts > 0));
}

#[test]
fn stamps_follow_the_sweep_period_and_sensor_offsets() {
    let mut sim = Simulator::new(Scenario::load("busy_crossing").unwrap(), TEST_SEED).unwrap();
    let start = sim.scenario().start_stamp_ns;
    let f0 = sim.next_frame();
    let f1 = sim.next_frame();
    assert_eq!(f1.stamp_ns - f0.stamp_ns, SWEEP_PERIOD_NS);
    // The frame stamp is the stamp of the first sensor by name (lidar_ne, offset 0).
    assert_eq!(f0.stamp_ns, start);
    let nw = f0.sensors.iter().find(|s| s.sensor == "lidar_nw").unwrap();
    assert_eq!(nw.stamp_ns, start + 30_000_000);
    assert_eq!((nw.rows, nw.cols), (32, 1800));
    assert!(f0.sensors.iter().all(|s| !s.cloud.is_empty()));
}

#[test]
fn gt_boxes_use_merged_vehicle_class_and_consistent_motion() {
    let mut sim = Simulator::new(Scenario::load("busy_crossing").unwrap(), TEST_SEED).unwrap();
    let mut f = sim.next_frame();
    for _ in 0..5 {
        f = sim.next_frame();
    }
    let boxes = f.gt_boxes();
    assert_eq!(boxes.len(), f.objects.len());
    let token = DetectionFile::token(f.stamp_ns);
    for (b, o) in boxes.iter().zip(&f.objects) {
        assert_eq!(b.sample_token, token);
        assert_eq!(b.track_id.as_deref(), Some(o.track_id.to_string().as_str()));
        let expect = match o.kind {
            BodyKind::Pedestrian => "pedestrian",
            BodyKind::Cyclist => "bicycle",
            _ => "car",
        };
        assert_eq!(b.detection_name, expect);
        let dyaw = (b.yaw() - o.yaw_rad).rem_euclid(std::f64::consts::TAU);
        assert!(
            dyaw < 1e-9 || std::f64::consts::TAU - dyaw < 1e-9,
            "yaw {} vs {}",
            b.yaw(),
            o.yaw_rad
        );
        assert_eq!(b.size, [o.size_lwh_m[1], o.size_lwh_m[0], o.size_lwh_m[2]]);
        // Previous-frame pose is about one period of motion behind (speeds change slowly).
        let moved = [0, 1].map(|k| o.center_m[k] - o.prev_center_m[k]);
        let predicted = [0, 1].map(|k| o.velocity_mps[k] * 0.1);
        if o.prev_center_m != o.center_m {
            assert!(
                (moved[0] - predicted[0]).hypot(moved[1] - predicted[1]) < 0.15,
                "{o:?}"
            );
        }
        assert!(o.velocity_mps[0].hypot(o.velocity_mps[1]) <= 15.5);
    }
    let kinds: BTreeSet<&str> = f.objects.iter().map(|o| o.kind.name()).collect();
    assert!(
        kinds.contains("car") && kinds.contains("pedestrian"),
        "{kinds:?}"
    );
}

use std::collections::BTreeSet;

#[test]
fn organized_cloud_puts_each_point_in_its_cell_and_zeros_elsewhere() {
    let mut sim = Simulator::new(Scenario::load("t_junction").unwrap(), TEST_SEED).unwrap();
    let f = sim.next_frame();
    let sf = &f.sensors[0];
    assert_eq!((sf.rows, sf.cols), (64, 2048));
    let (org, index) = sf.organized();
    assert_eq!(org.len(), 64 * 2048);
    org.validate().unwrap();
    let mut filled = 0;
    for (cell, idx) in index.iter().enumerate() {
        match idx {
            Some(i) => {
                let i = *i as usize;
                assert_eq!(org.xyz[cell], sf.cloud.xyz[i]);
                assert_eq!(org.ring[cell], sf.cloud.ring[i]);
                assert_eq!(cell % 2048, sf.column[i] as usize);
                filled += 1;
            }
            None => assert_eq!(org.xyz[cell], [0.0; 3]),
        }
    }
    assert_eq!(filled, sf.cloud.len());
}

#[test]
fn site_description_round_trips_through_yaml_and_maps_sensor_origin() {
    let sim = Simulator::new(crossing(), TEST_SEED).unwrap();
    let site = sim.site();
    let text = serde_norway::to_string(&site).unwrap();
    let back: SiteDescription = serde_norway::from_str(&text).unwrap();
    assert_eq!(back, site);
    let s = &site.sensors[0];
    let iso = s.site_from_sensor();
    let o = iso * nalgebra::Point3::origin();
    assert!((o.x - s.xyz_m[0]).abs() < 1e-12 && (o.z - s.xyz_m[2]).abs() < 1e-12);
    // Positive pitch tilts the sensor's x axis below the horizon.
    let x = iso.rotation * nalgebra::Vector3::x();
    assert!(x.z < -0.1, "{x:?}");
    // Matches the simulator's own rotation.
    let rig = &sim.rigs[0];
    let d = mat_vec(&rig.rot, [1.0, 0.0, 0.0]);
    assert!((d[2] as f64 - x.z).abs() < 1e-6);
}

#[test]
fn every_scenario_file_in_config_loads_and_simulates_a_frame() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "yaml") {
            continue;
        }
        let scenario = Scenario::load(&path.display().to_string())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut sim = Simulator::new(scenario, 5).unwrap();
        let frame = sim.next_frame();
        assert!(
            frame.sensors.iter().all(|s| s.cloud.len() > 1000),
            "{}",
            path.display()
        );
        n += 1;
    }
    assert!(n >= 4, "{n} scenario files");
}

#[test]
fn bays_are_taken_by_occupancy_and_parked_within_the_jitter_per_seed() {
    let parked = |s: &Scenario, seed: u64| -> Vec<[f64; 3]> {
        let mut sim = Simulator::new(s.clone(), seed).unwrap();
        let f = sim.next_frame();
        f.objects
            .iter()
            .filter(|o| o.parked)
            .map(|o| [o.center_m[0], o.center_m[1], o.yaw_rad])
            .collect()
    };
    let base = crossing();
    let fixed = parked(&base, 1);
    assert!(!fixed.is_empty(), "the crossing has parked vehicles");
    assert_eq!(
        fixed,
        parked(&base, 2),
        "without occupancy or jitter every seed"
    );
    let mut s = base.clone();
    for st in &mut s.statics {
        if let StaticSpec::Parked {
            occupancy,
            jitter_m,
            ..
        } = st
        {
            *occupancy = 0.5;
            *jitter_m = 0.3;
        }
    }
    let mut counts = Vec::new();
    for seed in 1..=8 {
        let p = parked(&s, seed);
        // Each vehicle within the jitter of a bay: 0.3 m along and across, 3 degrees.
        for q in &p {
            let near = fixed.iter().any(|f| {
                (q[0] - f[0]).hypot(q[1] - f[1]) <= 0.3 * 2f64.sqrt() + 1e-9
                    && (q[2] - f[2]).abs() <= 3f64.to_radians() + 1e-9
            });
            assert!(near, "seed {seed}: {q:?} is in no bay");
        }
        counts.push(p.len());
    }
    assert!(counts.iter().any(|&n| n < fixed.len()), "{counts:?}");
    assert!(counts.iter().any(|&n| n > 0), "{counts:?}");
    assert_eq!(parked(&s, 3), parked(&s, 3), "one seed, one draw");
    // Out-of-range values are named.
    if let Some(StaticSpec::Parked { occupancy, .. }) = s
        .statics
        .iter_mut()
        .find(|x| matches!(x, StaticSpec::Parked { .. }))
    {
        *occupancy = 1.5;
    }
    let e = Simulator::new(s, 1).unwrap_err().to_string();
    assert!(e.contains("occupancy"), "{e}");
}
