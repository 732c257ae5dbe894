//! `rsu import tumtraf --src DIR --out DIR`: a public dataset's own files into what the rest of the
//! project reads:
//!
//! - `DIR/bag/`: rosbag2 MCAP; one `sensor_msgs/msg/PointCloud2` topic `/<sensor>/points` per LiDAR
//!   (frame id = the sensor id, the points in the sensor frame as the dataset stores them, in the
//!   Ouster driver's layout: x, y, z, intensity, t, ring; the PCDs' reflectivity and ambient
//!   are not carried), each message stamped with the frame's real stamp (from its file name), in
//!   stamp order; `/tf_static` with one `site -> sensor` transform per LiDAR (the site frame is the
//!   root: `s110_base` for TUMTraf S110);
//! - `DIR/gt.json`: ground truth in the site frame, nuScenes detection-results format keyed by
//!   the synchronized frame's token, as `rsu label` keys its labels (see
//!   `rsu_perception::dataset::tumtraf` for poses, class mapping and velocities).
//!
//! A point cloud that cannot be read is reported by name, counted and left out (and so is its
//! ground truth); the run then exits with status 3. Everything else wrong (no frames, no pose for a
//! sensor, a label file that is not OpenLABEL 1.0) stops the import with an error that names the
//! file.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context as _, bail};
use rsu_bag::{BagWriter, WriterOptions, qos_profiles_yaml};
use rsu_msgs::RosMsg;
use rsu_msgs::builtin_interfaces::Time;
use rsu_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use rsu_msgs::pointcloud2::encode_ouster;
use rsu_msgs::schema::ros2msg_definition;
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::std_msgs::Header;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_perception::dataset::tumtraf;
use rsu_perception::io::pcd::read_pcd;
use rsu_pipeline::cdr::to_cdr;

/// Datasets `rsu import` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Dataset {
    /// TUMTraf / A9 Intersection: `<sec>_<nsec>_<sensor>.pcd` with OpenLABEL `.json` labels and the
    /// dev-kit's `<sensor>.json` calibration, flat or in the dataset's folders.
    Tumtraf,
    /// V2X-Sim 2.0: nuScenes-style tables (v2.0/*.json) and the RSU's LIDAR_TOP_id_0 `.pcd.bin`
    /// files; the site frame `rsu_site` is the RSU's own frame.
    #[value(name = "v2x-sim")]
    V2xSim,
}

/// Arguments of `rsu import`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The dataset's layout.
    #[arg(value_enum)]
    pub dataset: Dataset,
    /// The dataset folder (searched recursively).
    #[arg(long)]
    pub src: PathBuf,
    /// Output directory (created): DIR/bag/ and DIR/gt.json. DIR/bag must not exist or be empty.
    #[arg(long)]
    pub out: PathBuf,
    /// Largest stamp difference between LiDARs of one synchronized frame, milliseconds (as
    /// `rsu label --max-sync-gap-ms`; the ground truth is keyed by the same groups).
    #[arg(long, default_value_t = 50.0)]
    pub max_sync_gap_ms: f64,
    /// V2X-Sim: import only these scenes (by name; repeatable); default every scene.
    #[arg(long)]
    pub scene: Vec<String>,
    /// V2X-Sim: every RSU sweep, not only the annotated key frames (frames without annotations
    /// are then in the bag but not in gt.json, and `rsu eval` counts labels there as false).
    #[arg(long)]
    pub all_sweeps: bool,
    /// No progress bar (progress is still logged).
    #[arg(long)]
    pub quiet: bool,
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Messages per topic.
    pub topic_messages: BTreeMap<String, u64>,
    /// Point clouds that could not be read (left out), with the reason.
    pub skipped: Vec<(PathBuf, String)>,
    /// Labeled frames in gt.json.
    pub gt_frames: usize,
    /// GT boxes per detection name.
    pub gt_boxes: BTreeMap<String, usize>,
    /// The site frame.
    pub site_frame: String,
}

impl Summary {
    /// Every point cloud went in.
    pub fn complete(&self) -> bool {
        self.skipped.is_empty()
    }
}

/// The topic of a sensor.
pub fn topic_of(sensor: &str) -> String {
    format!("/{sensor}/points")
}

/// Runs `rsu import`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    match args.dataset {
        Dataset::Tumtraf => import_tumtraf(&args),
        Dataset::V2xSim => import_v2x_sim(&args),
    }
}

/// A progress bar over `n` point clouds (hidden with --quiet).
fn progress(quiet: bool, n: usize) -> indicatif::ProgressBar {
    super::progress_bar(
        quiet,
        n as u64,
        "rsu import [{bar:30}] {pos}/{len} point clouds, {per_sec}, ETA {eta}",
    )
}

/// A bag with /tf_static (`site -> sensor` per sensor, stamped `stamp_ns`) and one cloud topic per
/// sensor.
fn create_bag(
    bag_dir: &std::path::Path,
    site_frame: &str,
    sensors: &[(String, nalgebra::Isometry3<f64>)],
    stamp_ns: i64,
) -> anyhow::Result<BagWriter> {
    let mut bag = BagWriter::create(bag_dir, &WriterOptions::default())
        .with_context(|| format!("creating the bag {}", bag_dir.display()))?;
    bag.add_topic(
        "/tf_static",
        TFMessage::ROS_NAME,
        &ros2msg_definition::<TFMessage>(),
        &qos_profiles_yaml(true, true, 1),
    )?;
    for (s, _) in sensors {
        bag.add_topic(
            &topic_of(s),
            PointCloud2::ROS_NAME,
            &ros2msg_definition::<PointCloud2>(),
            &qos_profiles_yaml(false, false, 10),
        )?;
    }
    let tf = TFMessage {
        transforms: sensors
            .iter()
            .map(|(s, iso)| {
                let (t, q) = (iso.translation.vector, iso.rotation.quaternion());
                TransformStamped {
                    header: Header {
                        stamp: Time::from_nanos(stamp_ns),
                        frame_id: site_frame.to_string(),
                    },
                    child_frame_id: s.clone(),
                    transform: Transform {
                        translation: Vector3 {
                            x: t.x,
                            y: t.y,
                            z: t.z,
                        },
                        rotation: Quaternion {
                            x: q.i,
                            y: q.j,
                            z: q.k,
                            w: q.w,
                        },
                    },
                }
            })
            .collect(),
    };
    bag.write("/tf_static", stamp_ns, &to_cdr(&tf)?)?;
    Ok(bag)
}

/// Writes one cloud (sensor frame) as `/<sensor>/points`.
fn write_cloud(
    bag: &mut BagWriter,
    sensor: &str,
    stamp_ns: i64,
    cloud: rsu_perception::cloud::Cloud,
) -> anyhow::Result<String> {
    let header = Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: sensor.to_string(),
    };
    let n = cloud.len() as u32;
    let msg = encode_ouster(&super::simulate::wire_cloud(cloud), header, 1, n)?;
    let topic = topic_of(sensor);
    bag.write(&topic, stamp_ns, &to_cdr(&msg)?)
        .with_context(|| format!("writing {topic}"))?;
    Ok(topic)
}

fn import_v2x_sim(args: &Args) -> anyhow::Result<Summary> {
    use rsu_perception::dataset::v2x_sim::{self, V2xSim};
    let started = Instant::now();
    let data = V2xSim::load(&args.src)
        .with_context(|| format!("reading the V2X-Sim folder {}", args.src.display()))?;
    let (frames, ego_from_lidar) = data.rsu_frames(&args.scene, args.all_sweeps)?;
    let sensor = v2x_sim::RSU_CHANNEL.to_string();
    let site_frame = v2x_sim::SITE_FRAME.to_string();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let bag_dir = args.out.join("bag");
    let mut bag = create_bag(
        &bag_dir,
        &site_frame,
        &[(sensor.clone(), ego_from_lidar)],
        frames[0].stamp_ns,
    )?;
    let bar = progress(args.quiet, frames.len());
    let mut topic_messages: BTreeMap<String, u64> = BTreeMap::new();
    topic_messages.insert("/tf_static".into(), 1);
    let (mut skipped, mut kept) = (Vec::new(), Vec::new());
    for f in &frames {
        bar.inc(1);
        // nuScenes' LidarPointCloud layout: x, y, z, intensity, ring.
        match rsu_perception::io::kitti::read_kitti_bin(&f.file, 5) {
            Ok(cloud) => {
                let topic = write_cloud(&mut bag, &sensor, f.stamp_ns, cloud)?;
                *topic_messages.entry(topic).or_default() += 1;
                kept.push(f.clone());
            }
            Err(e) => {
                tracing::warn!(file = %f.file.display(), error = %e, "point cloud left out");
                skipped.push((f.file.clone(), e.to_string()));
            }
        }
    }
    bar.finish_and_clear();
    if kept.is_empty() {
        bail!(
            "no RSU point cloud under {} could be read",
            args.src.display()
        );
    }
    bag.finish()
        .with_context(|| format!("finishing the bag {}", bag_dir.display()))?;
    let (mut gt, left_out) = data.ground_truth(&kept)?;
    gt.meta
        .insert("site_frame".into(), site_frame.clone().into());
    gt.meta
        .insert("src".into(), args.src.display().to_string().into());
    gt.write(&args.out.join("gt.json"))
        .context("writing gt.json")?;
    for (class, n) in &left_out {
        tracing::info!(class = %class, objects = n, "category left out of the ground truth");
    }
    let mut gt_boxes: BTreeMap<String, usize> = BTreeMap::new();
    for b in gt.results.values().flatten() {
        *gt_boxes.entry(b.detection_name.clone()).or_default() += 1;
    }
    tracing::info!(
        point_clouds = kept.len(),
        gt_frames = gt.results.len(),
        gt_boxes = ?gt_boxes,
        wall_s = format!("{:.2}", started.elapsed().as_secs_f64()),
        out = %args.out.display(),
        "imported"
    );
    Ok(Summary {
        topic_messages,
        skipped,
        gt_frames: gt.results.len(),
        gt_boxes,
        site_frame,
    })
}

fn import_tumtraf(args: &Args) -> anyhow::Result<Summary> {
    let started = Instant::now();
    if !(args.max_sync_gap_ms > 0.0 && args.max_sync_gap_ms.is_finite()) {
        bail!(
            "--max-sync-gap-ms must be positive, got {}",
            args.max_sync_gap_ms
        );
    }
    let scan = tumtraf::scan(&args.src)
        .with_context(|| format!("reading the TUMTraf folder {}", args.src.display()))?;
    let poses = tumtraf::sensor_poses(&scan)?;
    let sensors = scan.sensors();
    let site_frame = poses[&sensors[0]].site_frame.clone();
    for s in &sensors {
        tracing::info!(sensor = %s, pose_from = %poses[s].source.display(), "sensor");
    }
    for p in &scan.orphan_labels {
        tracing::warn!(file = %p.display(), "label file without a point cloud of the same name: not imported");
    }

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let bag_dir = args.out.join("bag");
    let placed: Vec<(String, nalgebra::Isometry3<f64>)> = sensors
        .iter()
        .map(|s| (s.clone(), poses[s].site_from_sensor))
        .collect();
    let mut bag = create_bag(&bag_dir, &site_frame, &placed, scan.frames[0].stamp_ns)?;
    let bar = progress(args.quiet, scan.frames.len());
    let mut topic_messages: BTreeMap<String, u64> = BTreeMap::new();
    topic_messages.insert("/tf_static".into(), 1);
    let mut skipped = Vec::new();
    let mut imported = Vec::with_capacity(scan.frames.len());
    for (i, f) in scan.frames.iter().enumerate() {
        bar.inc(1);
        let pcd = match read_pcd(&f.pcd) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(file = %f.pcd.display(), error = %e, "point cloud left out");
                skipped.push((f.pcd.clone(), e.to_string()));
                continue;
            }
        };
        let topic = write_cloud(&mut bag, &f.sensor, f.stamp_ns, pcd.cloud)
            .with_context(|| format!("importing {}", f.pcd.display()))?;
        *topic_messages.entry(topic).or_default() += 1;
        imported.push(i);
        if args.quiet && (i + 1) % 100 == 0 {
            tracing::info!(done = i + 1, of = scan.frames.len(), "point clouds");
        }
    }
    bar.finish_and_clear();
    if imported.is_empty() {
        bail!(
            "no point cloud under {} could be read (first: {})",
            args.src.display(),
            skipped
                .first()
                .map(|(p, e)| format!("{}: {e}", p.display()))
                .unwrap_or_default()
        );
    }
    bag.finish()
        .with_context(|| format!("finishing the bag {}", bag_dir.display()))?;

    // Ground truth of the frames that went into the bag, grouped as `rsu label` groups them.
    let kept = tumtraf::Scan {
        frames: imported.iter().map(|&i| scan.frames[i].clone()).collect(),
        ..scan.clone()
    };
    let max_gap_ns = (args.max_sync_gap_ms * 1e6).round() as i64;
    let (mut gt, stats) = tumtraf::ground_truth(&kept, &poses, max_gap_ns)?;
    gt.meta
        .insert("site_frame".into(), site_frame.clone().into());
    gt.meta
        .insert("src".into(), args.src.display().to_string().into());
    if !skipped.is_empty() {
        gt.meta
            .insert("skipped_point_clouds".into(), skipped.len().into());
    }
    gt.write(&args.out.join("gt.json"))
        .context("writing gt.json")?;
    for (class, n) in &stats.left_out {
        tracing::info!(class = %class, objects = n, "TUMTraf class left out of the ground truth");
    }
    if stats.unlabeled_groups > 0 {
        tracing::warn!(
            frames = stats.unlabeled_groups,
            "frames without any label file are in the bag but not in gt.json: predictions there count as false positives in `rsu eval`; evaluate a labeled sequence"
        );
    }
    let summary = Summary {
        topic_messages,
        skipped,
        gt_frames: gt.results.len(),
        gt_boxes: stats.boxes,
        site_frame,
    };
    tracing::info!(
        point_clouds = imported.len(),
        gt_frames = summary.gt_frames,
        gt_boxes = ?summary.gt_boxes,
        site_frame = %summary.site_frame,
        wall_s = format!("{:.2}", started.elapsed().as_secs_f64()),
        out = %args.out.display(),
        "imported"
    );
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsu_perception::labels::DetectionFile;
    use rsu_pipeline::{BagSource, BagSourceOptions, FrameAssembler, for_each_frame};
    use std::path::Path;

    const SEC: i64 = 1_646_667_310;

    /// Every synchronized frame of a bag, as `rsu label` reads them.
    fn bag_frames(bag: &Path) -> Vec<rsu_perception::discovery::SyncFrame> {
        let mut src = BagSource::open(bag, &BagSourceOptions::default()).unwrap();
        let mut asm = FrameAssembler::new(src.placer.topics().to_vec(), 50_000_000);
        let mut frames = Vec::new();
        for_each_frame(&mut src, &mut asm, None, |f| {
            frames.push(f);
            Ok(())
        })
        .unwrap();
        frames
    }

    /// An ASCII PCD in the TUMTraf layout (with its `ring` SIZE 1 quirk).
    fn write_pcd(path: &Path, points: &[[f32; 3]]) {
        let mut s = String::from(
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n\
             FIELDS x y z intensity t reflectivity ring ambient range\n\
             SIZE 4 4 4 4 4 2 1 2 4\nTYPE F F F F U U U U U\nCOUNT 1 1 1 1 1 1 1 1 1\n",
        );
        s += &format!(
            "WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n",
            n = points.len()
        );
        for (i, p) in points.iter().enumerate() {
            s += &format!(
                "{} {} {} 40 {} 20 {} 300 1000\n",
                p[0],
                p[1],
                p[2],
                i * 1000,
                i % 64
            );
        }
        std::fs::write(path, s).unwrap();
    }

    /// A car-sized block of points centred at `c` (sensor frame), 0.2 m apart.
    fn block(c: [f32; 3]) -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..20 {
            for j in 0..8 {
                v.push([
                    c[0] - 1.9 + 0.2 * i as f32,
                    c[1] - 0.7 + 0.2 * j as f32,
                    c[2],
                ]);
            }
        }
        v
    }

    /// A TUMTraf-dialect label file with one car at `car` (sensor frame, heading 0), one
    /// pedestrian and one OTHER object.
    fn write_label(path: &Path, stamp_s: f64, sensor: &str, car: [f64; 3]) {
        let obj = |uid: &str, kind: &str, c: [f64; 3], l: f64| {
            serde_json::json!({ uid: {"object_data": {
                "name": format!("{kind}_{}", &uid[..8]), "type": kind, "bbox": [],
                "cuboid": {"name": "shape3D", "val": [c[0], c[1], c[2], 0.0, 0.0, 0.0, 1.0, l, 1.8, 1.5],
                    "attributes": {"num": [{"name": "num_points", "val": 160}],
                                   "text": [{"name": "sensor_id", "val": sensor}]}}}}})
        };
        let mut objects = obj("190cef70-29db-4c16-a73a-827b2d05b82e", "CAR", car, 4.0);
        for (uid, kind) in [
            ("2a0b1c4d-0000-4000-8000-000000000001", "PEDESTRIAN"),
            ("2a0b1c4d-0000-4000-8000-000000000002", "OTHER"),
        ] {
            let o = obj(uid, kind, [0.0, 8.0, -6.5], 0.6);
            objects
                .as_object_mut()
                .unwrap()
                .extend(o.as_object().unwrap().clone());
        }
        let doc = serde_json::json!({"openlabel": {
            "metadata": {"schema_version": "1.0.0"},
            "frames": {"0": {"objects": objects, "frame_properties": {"timestamp": stamp_s}}}}});
        std::fs::write(path, serde_json::to_vec(&doc).unwrap()).unwrap();
    }

    /// Calibration: the sensor yawed by +90 degrees, at (1, 2, 7) in `s110_base`.
    fn write_calibration(path: &Path, sensor: &str, x: f64) {
        let m = serde_json::json!({
            format!("transformation_matrix_{sensor}_to_s110_base"):
                [[0.0, -1.0, 0.0, x], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 7.0], [0.0, 0.0, 0.0, 1.0]]
        });
        std::fs::write(path, serde_json::to_vec(&m).unwrap()).unwrap();
    }

    #[test]
    fn two_lidars_import_into_a_bag_whose_frames_match_the_ground_truth() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        // The dataset's own layout: point_clouds/<sensor>/ and labels_point_clouds/<sensor>/.
        for s in ["s110_lidar_ouster_south", "s110_lidar_ouster_north"] {
            std::fs::create_dir_all(src.join("point_clouds").join(s)).unwrap();
            std::fs::create_dir_all(src.join("labels_point_clouds").join(s)).unwrap();
        }
        write_calibration(
            &src.join("s110_lidar_ouster_south.json"),
            "s110_lidar_ouster_south",
            1.0,
        );
        write_calibration(
            &src.join("s110_lidar_ouster_north.json"),
            "s110_lidar_ouster_north",
            1.0,
        );
        // The car drives along the sensor's +x at 10 m/s: site +y.
        for k in 0..3_i64 {
            let x = 10.0 + k as f64;
            for (s, offset_ns) in [
                ("s110_lidar_ouster_south", 0),
                ("s110_lidar_ouster_north", 4_000_000),
            ] {
                let stamp = SEC * 1_000_000_000 + 53_239_541 + k * 100_000_000 + offset_ns;
                let name = format!("{}_{:09}_{s}", stamp / 1_000_000_000, stamp % 1_000_000_000);
                let pcd = src.join("point_clouds").join(s).join(format!("{name}.pcd"));
                write_pcd(&pcd, &block([x as f32, 0.0, -6.0]));
                // The north LiDAR's second frame is labeled too; its car is the same uuid.
                if s.ends_with("south") || k == 1 {
                    let label = src
                        .join("labels_point_clouds")
                        .join(s)
                        .join(format!("{name}.json"));
                    write_label(&label, stamp as f64 * 1e-9, s, [x, 0.0, -6.0]);
                }
            }
        }
        // A broken point cloud is named, left out, and makes the run partial.
        let broken = src.join(
            "point_clouds/s110_lidar_ouster_south/1646667311_000000000_s110_lidar_ouster_south.pcd",
        );
        std::fs::write(&broken, "VERSION 0.7\nFIELDS x y\n").unwrap();

        let out = dir.path().join("out");
        let summary = run(Args {
            dataset: Dataset::Tumtraf,
            src: src.clone(),
            out: out.clone(),
            max_sync_gap_ms: 50.0,
            scene: Vec::new(),
            all_sweeps: false,
            quiet: true,
        })
        .unwrap();
        assert!(!summary.complete());
        assert_eq!(summary.skipped.len(), 1);
        assert_eq!(summary.skipped[0].0, broken);
        assert_eq!(summary.site_frame, "s110_base");
        assert_eq!(summary.topic_messages["/s110_lidar_ouster_south/points"], 3);
        assert_eq!(summary.topic_messages["/s110_lidar_ouster_north/points"], 3);

        let gt = DetectionFile::read(&out.join("gt.json")).unwrap();
        assert_eq!(gt.results.len(), 3);
        let frames = bag_frames(&out.join("bag"));
        assert_eq!(frames.len(), 3);
        for (k, f) in frames.iter().enumerate() {
            // Tokens: the first sensor by name (north) names the frame.
            let token = DetectionFile::token(f.stamp_ns);
            let boxes = &gt.results[&token];
            assert_eq!(f.clouds.len(), 2);
            // One car (kept once although the north file of frame 1 labels it too) and one
            // pedestrian; OTHER is left out.
            let names: Vec<&str> = boxes.iter().map(|b| b.detection_name.as_str()).collect();
            assert_eq!(names, vec!["car", "pedestrian"], "{token}");
            let car = &boxes[0];
            // Sensor (x, 0, -6) -> site (1 - 0, 2 + x, 1): the car's points are inside its box.
            let x = 10.0 + k as f64;
            for (got, want) in car.translation.iter().zip([1.0, 2.0 + x, 1.0]) {
                assert!((got - want).abs() < 1e-6, "{:?}", car.translation);
            }
            assert!((car.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
            assert_eq!(car.size, [1.8, 4.0, 1.5]);
            assert_eq!(car.num_pts, Some(160));
            assert!(
                (car.velocity[0]).abs() < 1e-6 && (car.velocity[1] - 10.0).abs() < 0.5,
                "{:?}",
                car.velocity
            );
            for c in &f.clouds {
                let inside = c
                    .xyz_site
                    .iter()
                    .filter(|p| {
                        (f64::from(p[0]) - car.translation[0]).abs() <= 0.9
                            && (f64::from(p[1]) - car.translation[1]).abs() <= 2.0
                    })
                    .count();
                assert_eq!(inside, 160, "frame {k}");
            }
        }
        assert_eq!(gt.meta["generator"], "rsu import tumtraf");
    }

    /// A V2X-Sim-shaped dataset: one scene of 3 key frames (5 Hz) and a sweep between each pair,
    /// the RSU (agent 0) at global (100, 50, 0) turned by +90 degrees with its LiDAR 5 m up, a
    /// vehicle agent's LiDAR (to be ignored), one car driving along global -x at 10 m/s and one
    /// barrier (left out). The car's points are a block at its position in the RSU LiDAR frame.
    fn write_v2x_sim(root: &Path) {
        use serde_json::json;
        let tables = root.join("v2.0");
        std::fs::create_dir_all(&tables).unwrap();
        for ch in ["LIDAR_TOP_id_0", "LIDAR_TOP_id_1"] {
            std::fs::create_dir_all(root.join("sweeps").join(ch)).unwrap();
        }
        let put = |name: &str, v: serde_json::Value| {
            std::fs::write(
                tables.join(format!("{name}.json")),
                serde_json::to_vec(&v).unwrap(),
            )
            .unwrap();
        };
        let (c, sn) = (
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        );
        put(
            "scene",
            json!([{"token": "sc", "name": "scene_5", "first_sample_token": "s0", "last_sample_token": "s2"}]),
        );
        put("sample", json!([0, 1, 2].map(|k| json!({"token": format!("s{k}"), "scene_token": "sc", "timestamp": 1_000_000 + k * 200_000}))));
        put(
            "sensor",
            json!([{"token": "rsu", "channel": "LIDAR_TOP_id_0", "modality": "lidar"},
                              {"token": "veh", "channel": "LIDAR_TOP_id_1", "modality": "lidar"}]),
        );
        put(
            "calibrated_sensor",
            json!([
            {"token": "cal0", "sensor_token": "rsu", "translation": [0.0, 0.0, 5.0], "rotation": [1.0, 0.0, 0.0, 0.0]},
            {"token": "cal1", "sensor_token": "veh", "translation": [0.0, 0.0, 1.8], "rotation": [1.0, 0.0, 0.0, 0.0]}]),
        );
        put(
            "ego_pose",
            json!([
            {"token": "e_rsu", "translation": [100.0, 50.0, 0.0], "rotation": [c, 0.0, 0.0, sn], "timestamp": 0},
            {"token": "e_veh", "translation": [0.0, 0.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0], "timestamp": 0}]),
        );
        put(
            "category",
            json!([{"token": "cat_car", "name": "vehicle.car"}, {"token": "cat_bar", "name": "movable_object.barrier"}]),
        );
        put(
            "instance",
            json!([{"token": "i_car", "category_token": "cat_car"}, {"token": "i_bar", "category_token": "cat_bar"}]),
        );
        let mut sample_data = Vec::new();
        let mut annotations = Vec::new();
        for k in 0..5_i64 {
            // Key frames at k = 0, 2, 4 (samples s0..s2), sweeps between them, every 100 ms.
            let t_us = 1_000_000 + k * 100_000;
            let key = k % 2 == 0;
            let sample = format!("s{}", k.div_euclid(2) + i64::from(!key));
            // The car in the site frame (the RSU's ego frame): x = 10 + 1 m per 100 ms... the
            // RSU is turned +90 degrees, so global -x is site +y: global (100 - d, 50 - 10) is
            // site (-10, d) for a car at global (100 - d, 40).
            let d = 20.0 + 1.0 * k as f64;
            let (gx, gy) = (100.0 - d, 40.0);
            // Site (x, y) = R(-90) (g - t): x = gy - 50 = -10, y = -(gx - 100) = d.
            let (sx, sy) = (gy - 50.0, -(gx - 100.0));
            let file = format!("sweeps/LIDAR_TOP_id_0/rsu_{k}.pcd.bin");
            let mut bytes = Vec::new();
            for i in 0..20 {
                for j in 0..8 {
                    // LiDAR frame = site frame lifted 5 m; the car's length runs along site y.
                    let p = [
                        sx as f32 - 0.7 + 0.2 * j as f32,
                        sy as f32 - 1.9 + 0.2 * i as f32,
                        0.8 - 5.0,
                        10.0,
                        3.0,
                    ];
                    for v in p {
                        bytes.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
            std::fs::write(root.join(&file), bytes).unwrap();
            sample_data.push(json!({"token": format!("sd{k}"), "sample_token": sample, "ego_pose_token": "e_rsu",
                "calibrated_sensor_token": "cal0", "timestamp": t_us, "is_key_frame": key, "filename": file,
                "fileformat": "pcd", "prev": "", "next": ""}));
            let vfile = format!("sweeps/LIDAR_TOP_id_1/veh_{k}.pcd.bin");
            std::fs::write(root.join(&vfile), [0_u8; 20]).unwrap();
            sample_data.push(json!({"token": format!("sv{k}"), "sample_token": sample, "ego_pose_token": "e_veh",
                "calibrated_sensor_token": "cal1", "timestamp": t_us, "is_key_frame": key, "filename": vfile}));
            if key {
                // Heading along global -x: rotation of pi about z.
                annotations.push(json!({"token": format!("a{k}"), "sample_token": sample, "instance_token": "i_car",
                    "translation": [gx, gy, 0.8], "size": [1.8, 4.0, 1.6], "rotation": [0.0, 0.0, 0.0, 1.0],
                    "num_lidar_pts": 160}));
                annotations.push(json!({"token": format!("b{k}"), "sample_token": sample, "instance_token": "i_bar",
                    "translation": [90.0, 60.0, 0.5], "size": [0.5, 2.0, 1.0], "rotation": [1.0, 0.0, 0.0, 0.0],
                    "num_lidar_pts": 12}));
            }
        }
        put("sample_data", serde_json::Value::Array(sample_data));
        put("sample_annotation", serde_json::Value::Array(annotations));
    }

    #[test]
    fn a_v2x_sim_fixture_imports_its_rsu_frames_and_labels_end_to_end() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("V2X-Sim-2.0");
        write_v2x_sim(&src);
        let out = dir.path().join("out");
        let args = |all_sweeps: bool, out: &Path| Args {
            dataset: Dataset::V2xSim,
            src: src.clone(),
            out: out.to_path_buf(),
            max_sync_gap_ms: 50.0,
            scene: Vec::new(),
            all_sweeps,
            quiet: true,
        };
        let summary = run(args(false, &out)).unwrap();
        assert!(summary.complete());
        assert_eq!(summary.site_frame, "rsu_site");
        assert_eq!(
            summary.topic_messages["/LIDAR_TOP_id_0/points"], 3,
            "key frames only"
        );
        assert_eq!(
            summary.topic_messages.len(),
            2,
            "the vehicle's LiDAR is not a sensor: {:?}",
            summary.topic_messages
        );
        let gt = DetectionFile::read(&out.join("gt.json")).unwrap();
        assert_eq!(gt.results.len(), 3);
        let frames = bag_frames(&out.join("bag"));
        assert_eq!(frames.len(), 3);
        for (k, f) in frames.iter().enumerate() {
            let boxes = &gt.results[&DetectionFile::token(f.stamp_ns)];
            assert_eq!(f.stamp_ns, 1_000_000_000 + k as i64 * 200_000_000);
            assert_eq!(boxes.len(), 1, "the barrier is left out");
            let car = &boxes[0];
            let d = 20.0 + 2.0 * k as f64;
            for (got, want) in car.translation.iter().zip([-10.0, d, 0.8]) {
                assert!((got - want).abs() < 1e-6, "{:?}", car.translation);
            }
            // Global heading pi, RSU turned +pi/2: site heading +pi/2 (along site +y).
            assert!(
                (car.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-6,
                "{}",
                car.yaw()
            );
            assert!(
                car.velocity[0].abs() < 1e-6 && (car.velocity[1] - 10.0).abs() < 1e-6,
                "{:?}",
                car.velocity
            );
            assert_eq!((car.size, car.num_pts), ([1.8, 4.0, 1.6], Some(160)));
            let inside = f.clouds[0]
                .xyz_site
                .iter()
                .filter(|p| {
                    (f64::from(p[0]) + 10.0).abs() <= 0.9 && (f64::from(p[1]) - d).abs() <= 2.0
                })
                .count();
            assert_eq!(
                inside, 160,
                "frame {k}: the points are in the site frame where the box is"
            );
        }
        // Every sweep on request.
        let all = run(args(true, &dir.path().join("all"))).unwrap();
        assert_eq!(all.topic_messages["/LIDAR_TOP_id_0/points"], 5);
        // A scene that is not there names the scenes that are.
        let e = run(Args {
            scene: vec!["scene_9".into()],
            ..args(false, &dir.path().join("none"))
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("scene_5"), "{e:#}");

        // rsu label runs on the imported bag and labels every frame.
        #[derive(clap::Parser)]
        struct Label {
            #[command(flatten)]
            args: super::super::label::Args,
        }
        let labels_dir = dir.path().join("labels");
        let label = <Label as clap::Parser>::try_parse_from([
            "label",
            "--bag",
            &out.join("bag").display().to_string(),
            "--out",
            &labels_dir.display().to_string(),
            "--quiet",
        ])
        .unwrap();
        super::super::label::run(label.args).unwrap();
        let labels = DetectionFile::read(&labels_dir.join("labels.json")).unwrap();
        assert_eq!(
            labels.results.keys().collect::<Vec<_>>(),
            gt.results.keys().collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_folder_without_frames_or_poses_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let args = |src: &Path| Args {
            dataset: Dataset::Tumtraf,
            src: src.to_path_buf(),
            out: dir.path().join("out"),
            max_sync_gap_ms: 50.0,
            scene: Vec::new(),
            all_sweeps: false,
            quiet: true,
        };
        let e = run(args(dir.path())).unwrap_err();
        assert!(
            format!("{e:#}").contains("no <sec>_<nsec>_<sensor>.pcd"),
            "{e:#}"
        );
        write_pcd(
            &dir.path()
                .join("1646667310_053239541_s110_lidar_ouster_south.pcd"),
            &block([10.0, 0.0, -6.0]),
        );
        let e = run(args(dir.path())).unwrap_err();
        assert!(
            format!("{e:#}").contains("s110_lidar_ouster_south: no pose"),
            "{e:#}"
        );
    }
}
