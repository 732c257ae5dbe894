use rsu_msgs::builtin_interfaces::Time;
use rsu_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use rsu_msgs::pointcloud2::Cloud;
use rsu_msgs::std_msgs::Header;

use super::*;

fn cloud(frame_id: &str, stamp_ns: i64, n: usize) -> PointCloud2 {
    let xyz: Vec<[f32; 3]> = (0..n).map(|i| [i as f32 * 0.1, 1.0, 0.5]).collect();
    let c = Cloud {
        xyz,
        ..Cloud::default()
    };
    let header = Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: frame_id.into(),
    };
    rsu_msgs::pointcloud2::encode_xyzi(&c, header).expect("encodes")
}

fn tf(parent: &str, child: &str, x: f64) -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y: 0.0, z: 5.0 },
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        }],
    }
}

const MS: i64 = 1_000_000;

#[test]
fn clouds_before_the_transform_wait_and_are_placed_in_arrival_order() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into()], None, None, 50 * MS);
    let mut frames = Vec::new();
    for k in 0..3 {
        frames.extend(intake.push(0, cloud("lidar_a", k * 100 * MS, 10)));
    }
    assert!(frames.is_empty(), "no site frame yet");
    assert_eq!(intake.pending(), 3);
    assert_eq!(intake.site_frame(), None);
    frames.extend(intake.add_tf(&tf("site", "lidar_a", 2.0)).unwrap());
    assert_eq!(intake.site_frame(), Some("site"));
    assert_eq!(intake.pending(), 0);
    frames.extend(intake.finish());
    let stamps: Vec<i64> = frames.iter().map(|f| f.frame.stamp_ns).collect();
    assert_eq!(stamps, [0, 100 * MS, 200 * MS]);
    // Placed by the transform: x shifted by 2 m, z by 5 m.
    let p = frames[0].frame.clouds[0].xyz_site[0];
    assert!(
        (p[0] - 2.0).abs() < 1e-6 && (p[2] - 5.5).abs() < 1e-6,
        "{p:?}"
    );
    assert_eq!(frames[0].sensor_names, ["lidar_a"]);
    assert_eq!(intake.counts().received, [3]);
    assert_eq!(intake.counts().unplaced, [0]);
}

#[test]
fn clouds_that_never_get_a_transform_are_counted_not_kept_without_limit() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into()], None, None, 50 * MS);
    let n = MAX_PENDING_CLOUDS + 5;
    for k in 0..n {
        assert!(
            intake
                .push(0, cloud("lidar_a", k as i64 * 100 * MS, 4))
                .is_empty()
        );
    }
    assert_eq!(intake.pending(), MAX_PENDING_CLOUDS);
    assert_eq!(intake.counts().unplaced, [5]);
    assert!(intake.finish().is_empty());
    assert_eq!(intake.counts().unplaced, [n as u64]);
}

#[test]
fn a_sensor_missing_from_the_tree_waits_while_the_others_flow() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into(), "/b".into()], None, None, 50 * MS);
    intake.add_tf(&tf("site", "lidar_a", 0.0)).unwrap();
    assert_eq!(intake.site_frame(), Some("site"));
    assert!(intake.push(1, cloud("lidar_b", 0, 4)).is_empty());
    assert_eq!(intake.pending(), 1, "lidar_b is not in the tree yet");
    intake.push(0, cloud("lidar_a", 0, 4));
    let mut frames = intake.add_tf(&tf("site", "lidar_b", 1.0)).unwrap();
    frames.extend(intake.finish());
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].frame.clouds.len(), 2, "both sensors in the frame");
}

#[test]
fn malformed_clouds_are_counted_and_dropped() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into()], None, None, 50 * MS);
    intake.add_tf(&tf("site", "lidar_a", 0.0)).unwrap();
    let mut bad = cloud("lidar_a", 0, 10);
    bad.data.truncate(7);
    assert!(intake.push(0, bad).is_empty());
    assert_eq!(intake.malformed(), [1]);
    assert_eq!(intake.pending(), 0, "a malformed cloud is not held");
}

#[test]
fn queue_drops_the_oldest_when_full_and_stale_frames_on_take() {
    let mut q = FrameQueue::new(2, Some(150 * MS));
    assert!(q.put(0, 'a').is_none());
    assert!(q.put(100 * MS, 'b').is_none());
    assert_eq!(q.put(200 * MS, 'c'), Some((0, 'a')));
    assert_eq!(q.take(), (Some((100 * MS, 'b')), 0));
    q.put(300 * MS, 'd');
    q.put(400 * MS, 'e');
    // 'c' (200 ms) was evicted by 'e'; 'd' is 100 ms older than the newest: young enough.
    assert_eq!(q.take(), (Some((300 * MS, 'd')), 0));
    q.put(600 * MS, 'f');
    // 'e' is 200 ms older than 'f' > 150 ms: stale.
    assert_eq!(q.take(), (Some((600 * MS, 'f')), 1));
    assert!(q.is_empty());
}

#[test]
fn queue_without_max_age_never_drops_for_age() {
    let mut q = FrameQueue::new(4, None);
    q.put(0, 1);
    q.put(10_000 * MS, 2);
    assert_eq!(q.take(), (Some((0, 1)), 0));
    assert_eq!(q.len(), 1);
}

#[test]
fn live_warmup_discovers_only_the_frames_young_enough() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into()], None, None, 50 * MS);
    intake.add_tf(&tf("site", "lidar_a", 0.0)).unwrap();
    let params = DiscoveryParams::default();
    let mut replay =
        DiscoveryWorker::new(params.clone(), vec!["/a".into()], 50 * MS, 10, None).unwrap();
    let mut live = DiscoveryWorker::new(params, vec!["/a".into()], 50 * MS, 10, None)
        .unwrap()
        .with_warmup_max_age_ns(Some(250 * MS));
    let mut frames = Vec::new();
    for k in 0..12 {
        frames.extend(intake.push(0, cloud("lidar_a", k * 100 * MS, 50)));
    }
    frames.extend(intake.finish());
    let (mut n_replay, mut n_live) = (Vec::new(), Vec::new());
    for f in frames {
        n_replay.extend(replay.push(f.clone()).unwrap());
        n_live.extend(live.push(f).unwrap());
    }
    assert_eq!(n_replay.len(), 12, "a replay discovers every warm-up frame");
    let live_stamps: Vec<i64> = n_live.iter().map(|f| f.frame.stamp_ns).collect();
    // Warm-up ends at the 10th frame (900 ms): 650..900 ms are young enough, then 1000, 1100.
    assert_eq!(
        live_stamps,
        [700 * MS, 800 * MS, 900 * MS, 1000 * MS, 1100 * MS]
    );
}

/// A flat ground (site z = 0 under a sensor 5 m up) and a car-sized block at (10, 5).
fn ground_and_car(frame_id: &str, stamp_ns: i64) -> PointCloud2 {
    let mut xyz = Vec::new();
    for i in 0..60 {
        for j in 0..60 {
            xyz.push([i as f32 * 0.5 - 15.0, j as f32 * 0.5 - 15.0 + 5.0, -5.0]);
        }
    }
    for i in 0..=20 {
        for k in 1..=8 {
            let (x, z) = (8.0 + i as f32 * 0.2, -5.0 + k as f32 * 0.2);
            xyz.push([x, 4.0, z]);
            xyz.push([x, 6.0, z]);
        }
    }
    let c = Cloud {
        xyz,
        ..Cloud::default()
    };
    let header = Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: frame_id.into(),
    };
    rsu_msgs::pointcloud2::encode_xyzi(&c, header).expect("encodes")
}

/// Boxes at fixed places, recording the frames it was asked about.
#[derive(Debug)]
struct FixedBoxes {
    seen: std::sync::Arc<std::sync::Mutex<Vec<i64>>>,
}

impl BoxSource for FixedBoxes {
    fn boxes(&mut self, frame: &SyncFrame) -> Vec<rsu_perception::discovery::BoxPrior> {
        self.seen.lock().unwrap().push(frame.stamp_ns);
        let at = |x: f64, y: f64, score: f64| rsu_perception::discovery::BoxPrior {
            centre: [x, y, 0.8],
            length_m: 4.4,
            width_m: 2.2,
            height_m: 1.8,
            yaw: 0.0,
            score,
        };
        // The car, and a box on empty ground (no points above it: dropped).
        vec![at(10.0, 5.0, 0.9), at(-8.0, -6.0, 0.95)]
    }
}

#[test]
fn a_box_source_replaces_discovery_after_the_same_warm_up() {
    let mut intake = DiscoveryIntake::new(vec!["/a".into()], None, None, 50 * MS);
    intake.add_tf(&tf("site", "lidar_a", 0.0)).unwrap();
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let mut worker = DiscoveryWorker::new(
        DiscoveryParams::default(),
        vec!["/a".into()],
        50 * MS,
        3,
        None,
    )
    .unwrap()
    .with_box_source(
        Box::new(FixedBoxes {
            seen: std::sync::Arc::clone(&seen),
        }),
        PriorParams::default(),
    );
    let mut frames = Vec::new();
    for k in 0..6 {
        frames.extend(intake.push(0, ground_and_car("lidar_a", k * 100 * MS)));
    }
    frames.extend(intake.finish());
    let mut out = Vec::new();
    for f in frames {
        let n = worker.push(f).unwrap();
        if out.is_empty() && !n.is_empty() {
            // The warm-up's frames come out together, once the ground is learned.
            assert_eq!(n.len(), 3);
        }
        out.extend(n);
    }
    out.extend(worker.finish());
    let stamps: Vec<i64> = (0..6).map(|k| k * 100 * MS).collect();
    assert_eq!(*seen.lock().unwrap(), stamps, "every frame once, in order");
    assert_eq!(
        out.iter().map(|f| f.frame.stamp_ns).collect::<Vec<_>>(),
        stamps
    );
    for f in &out {
        assert_eq!(f.msg.objects.len(), 1, "the car only: {:?}", f.msg.objects);
        let o = &f.msg.objects[0];
        let c = &o.bbox.center.position;
        assert!((c.x - 10.0).abs() < 0.3 && (c.y - 5.0).abs() < 0.3, "{c:?}");
        // Most of its 336 side points (the lowest rows are within the ground band).
        assert!(o.num_points >= 250, "{}", o.num_points);
    }
}
