//! `rsu simulate --scenario NAME|FILE --duration-s S --seed N --out DIR`: runs the RSU LiDAR
//! simulator (`rsu_perception::sim`) and writes
//!
//! - `DIR/bag/`: rosbag2 MCAP + `metadata.yaml`; one `sensor_msgs/msg/PointCloud2` topic per LiDAR
//!   in the Ouster driver's 48-byte layout, organised `rows x cols` in the sensor frame (no-returns
//!   as all-zero points), header stamp = sweep start; `/tf_static` (`tf2_msgs/msg/TFMessage`,
//!   transient local) with one `site -> sensor` transform per LiDAR;
//! - `DIR/gt.json`: nuScenes detection-results ground truth, one key per frame (the stamp of the
//!   first sensor by name), every object of the scene (also those with `num_pts` 0);
//! - `DIR/site.yaml`: the site description (site frame, ground, sensors with model, topic, frame id
//!   and pose);
//! - with `--point-labels`: `DIR/point_labels/<sensor>.bin`, per-point ground truth aligned with the
//!   points a PointCloud2 decoder yields (row-major, no-returns dropped): per frame a record
//!   `stamp_ns: i64, n: u32` then `n` x `(track_id: u32, ground: u8, vx, vy, vz: f32)`, little endian
//!   (track id 0 = static scene; velocity in the site frame, m/s).
//!
//! Simulation runs on the calling thread (rayon inside each frame); CDR encoding, compression and
//! writing run on a writer thread fed through a bounded channel.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, bail};

use rsu_bag::{BagWriter, ChunkCompression, WriterOptions, qos_profiles_yaml};
use rsu_msgs::RosMsg;
use rsu_msgs::builtin_interfaces::Time;
use rsu_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use rsu_msgs::pointcloud2::{self, encode_ouster};
use rsu_msgs::schema::ros2msg_definition;
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::std_msgs::Header;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_perception::cloud::Cloud;
use rsu_perception::labels::DetectionFile;
use rsu_perception::sim::{
    DEFAULT_SCENARIO, DEFAULT_SEED, SWEEP_PERIOD_NS, Scenario, SimFrame, Simulator,
};
use rsu_pipeline::cdr::to_cdr;

/// Arguments of `rsu simulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A shipped scenario (crossing, t_junction, busy_crossing) or a scenario YAML file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Simulated duration, seconds (10 frames per second).
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// Seed of every random draw (traffic, noise, dropout).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Output directory (created; DIR/bag must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write per-point ground truth to DIR/point_labels/.
    #[arg(long)]
    pub point_labels: bool,
    /// MCAP chunk compression: zstd, lz4 or none.
    #[arg(long, default_value = "zstd", value_parser = ["zstd", "lz4", "none"])]
    pub compression: String,
}

/// What a run produced (for `rsu demo` and the log).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Frames simulated.
    pub frames: u32,
    /// Mean returns per frame, per sensor name.
    pub mean_points_per_frame: BTreeMap<String, f64>,
    /// Messages per topic in the bag.
    pub topic_messages: BTreeMap<String, u64>,
    /// Wall time of the whole command, seconds.
    pub wall_s: f64,
    /// Wall time spent simulating (ray casting and traffic), seconds.
    pub simulate_s: f64,
    /// GT boxes written (over all frames).
    pub gt_boxes: usize,
}

/// The static TF topic.
const TF_STATIC_TOPIC: &str = "/tf_static";

/// Writes `bytes` to `path` atomically (temp name, then rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    rsu_perception::export::write_atomic(path, bytes)
        .with_context(|| format!("writing {}", path.display()))
}

/// An open per-point label file.
type LabelFile = (PathBuf, std::io::BufWriter<std::fs::File>);

/// One frame's encoded messages, handed to the writer thread.
struct Encoded {
    /// `(topic, stamp_ns, cdr bytes)` per sensor.
    clouds: Vec<(String, i64, Vec<u8>)>,
    /// `(sensor index, bytes)` of per-point labels.
    labels: Vec<(usize, Vec<u8>)>,
}

/// The simulator's cloud as the codec's cloud: the same four channels, moved, not copied
/// (`rsu_msgs` and `rsu_perception` do not depend on each other, so each has its own cloud type).
pub(crate) fn wire_cloud(cloud: Cloud) -> pointcloud2::Cloud {
    let Cloud {
        xyz,
        intensity,
        ring,
        time_offset_ns,
    } = cloud;
    pointcloud2::Cloud {
        xyz,
        intensity,
        ring,
        time_offset_ns,
    }
}

/// Encodes one frame: organised Ouster-layout PointCloud2 per sensor (and its labels).
fn encode_frame(
    frame: &SimFrame,
    topics: &[String],
    frame_ids: &[String],
    with_labels: bool,
) -> anyhow::Result<Encoded> {
    let mut clouds = Vec::with_capacity(frame.sensors.len());
    let mut labels = Vec::new();
    for (i, sf) in frame.sensors.iter().enumerate() {
        let (organised, index) = sf.organized();
        let organised = wire_cloud(organised);
        let header = Header {
            stamp: Time::from_nanos(sf.stamp_ns),
            frame_id: frame_ids[i].clone(),
        };
        let msg: PointCloud2 =
            encode_ouster(&organised, header, u32::from(sf.rows), u32::from(sf.cols))
                .with_context(|| format!("encoding the cloud of {}", sf.sensor))?;
        clouds.push((topics[i].clone(), sf.stamp_ns, to_cdr(&msg)?));
        if with_labels {
            let mut buf = Vec::with_capacity(12 + sf.cloud.len() * 17);
            buf.extend_from_slice(&sf.stamp_ns.to_le_bytes());
            buf.extend_from_slice(&(sf.cloud.len() as u32).to_le_bytes());
            for k in index.iter().flatten() {
                let k = *k as usize;
                buf.extend_from_slice(&sf.labels.track_id[k].to_le_bytes());
                buf.push(u8::from(sf.labels.ground[k]));
                for v in sf.labels.velocity_mps[k] {
                    buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            labels.push((i, buf));
        }
    }
    Ok(Encoded { clouds, labels })
}

/// Runs `rsu simulate`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    let started = Instant::now();
    if !(args.duration_s > 0.0 && args.duration_s <= 3600.0) {
        bail!("--duration-s must be in (0, 3600], got {}", args.duration_s);
    }
    let frames = (args.duration_s * 1e9 / SWEEP_PERIOD_NS as f64)
        .round()
        .max(1.0) as u32;
    let scenario = Scenario::load(&args.scenario)
        .with_context(|| format!("loading scenario {}", args.scenario))?;
    let name = scenario.name.clone();
    let mut sim = Simulator::new(scenario, args.seed).context("setting up the simulator")?;
    let site = sim.site();

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let site_yaml = serde_norway::to_string(&site).context("serialising site.yaml")?;
    write_atomic(&args.out.join("site.yaml"), site_yaml.as_bytes())?;

    let compression = match args.compression.as_str() {
        "lz4" => ChunkCompression::Lz4,
        "none" => ChunkCompression::None,
        _ => ChunkCompression::Zstd,
    };
    let bag_dir = args.out.join("bag");
    let mut bag = BagWriter::create(
        &bag_dir,
        &WriterOptions {
            compression,
            ..WriterOptions::default()
        },
    )
    .with_context(|| format!("creating the bag {}", bag_dir.display()))?;
    bag.add_topic(
        TF_STATIC_TOPIC,
        TFMessage::ROS_NAME,
        &ros2msg_definition::<TFMessage>(),
        &qos_profiles_yaml(true, true, 1),
    )
    .context("adding /tf_static")?;
    let topics: Vec<String> = site.sensors.iter().map(|s| s.topic.clone()).collect();
    let frame_ids: Vec<String> = site.sensors.iter().map(|s| s.frame_id.clone()).collect();
    for t in &topics {
        bag.add_topic(
            t,
            PointCloud2::ROS_NAME,
            &ros2msg_definition::<PointCloud2>(),
            &qos_profiles_yaml(false, false, 10),
        )
        .with_context(|| format!("adding topic {t}"))?;
    }
    let start_stamp = sim.scenario().start_stamp_ns;
    let tf = TFMessage {
        transforms: site
            .sensors
            .iter()
            .map(|s| {
                let [w, x, y, z] = s.quaternion_wxyz;
                TransformStamped {
                    header: Header {
                        stamp: Time::from_nanos(start_stamp),
                        frame_id: site.site_frame.clone(),
                    },
                    child_frame_id: s.frame_id.clone(),
                    transform: Transform {
                        translation: Vector3 {
                            x: s.xyz_m[0],
                            y: s.xyz_m[1],
                            z: s.xyz_m[2],
                        },
                        rotation: Quaternion { x, y, z, w },
                    },
                }
            })
            .collect(),
    };
    bag.write(TF_STATIC_TOPIC, start_stamp, &to_cdr(&tf)?)
        .context("writing /tf_static")?;

    let mut label_files = Vec::new();
    if args.point_labels {
        let dir = args.out.join("point_labels");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for s in &site.sensors {
            let path = dir.join(format!("{}.bin", s.name));
            let f = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            label_files.push((path, std::io::BufWriter::new(f)));
        }
    }

    tracing::info!(scenario = %name, frames, seed = args.seed, out = %args.out.display(), "simulating");
    // Writer thread: encode + CDR + compress + write, overlapped with the next frame's ray casting.
    let (tx, rx) = mpsc::sync_channel::<SimFrame>(2);
    let with_labels = args.point_labels;
    let writer = std::thread::spawn(move || -> anyhow::Result<(BagWriter, Vec<LabelFile>)> {
        let (mut t_enc, mut t_write) = (0.0, 0.0);
        for frame in rx {
            let t0 = Instant::now();
            let enc = encode_frame(&frame, &topics, &frame_ids, with_labels)?;
            t_enc += t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            for (topic, stamp, bytes) in &enc.clouds {
                bag.write(topic, *stamp, bytes)
                    .with_context(|| format!("writing {topic}"))?;
            }
            for (i, bytes) in &enc.labels {
                let (path, f) = &mut label_files[*i];
                f.write_all(bytes)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            t_write += t0.elapsed().as_secs_f64();
        }
        tracing::debug!(encode_s = t_enc, write_s = t_write, "bag writer thread");
        Ok((bag, label_files))
    });

    let mut gt = DetectionFile::default();
    gt.meta.insert("use_lidar".into(), true.into());
    gt.meta.insert("use_camera".into(), false.into());
    gt.meta.insert("use_radar".into(), false.into());
    gt.meta.insert("use_map".into(), false.into());
    gt.meta.insert("use_external".into(), false.into());
    gt.meta.insert("generator".into(), "rsu simulate".into());
    gt.meta.insert("scenario".into(), name.clone().into());
    gt.meta.insert("seed".into(), args.seed.into());
    let mut points: BTreeMap<String, u64> = BTreeMap::new();
    let mut simulate_s = 0.0;
    let mut send_failed = false;
    for _ in 0..frames {
        let t0 = Instant::now();
        let frame = sim.next_frame();
        simulate_s += t0.elapsed().as_secs_f64();
        gt.results
            .insert(DetectionFile::token(frame.stamp_ns), frame.gt_boxes());
        for sf in &frame.sensors {
            *points.entry(sf.sensor.clone()).or_default() += sf.cloud.len() as u64;
        }
        if tx.send(frame).is_err() {
            send_failed = true;
            break;
        }
    }
    drop(tx);
    let joined = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the bag writer thread panicked"))?;
    let (bag, label_files) = match joined {
        Ok(v) => v,
        Err(e) => return Err(e.context("writing the bag")),
    };
    if send_failed {
        bail!("the bag writer stopped early");
    }
    let mut topic_messages = BTreeMap::new();
    topic_messages.insert(TF_STATIC_TOPIC.to_string(), 1);
    for s in &site.sensors {
        topic_messages.insert(s.topic.clone(), u64::from(frames));
    }
    let total = bag.message_count();
    bag.finish()
        .with_context(|| format!("finishing the bag {}", bag_dir.display()))?;
    for (path, mut f) in label_files {
        f.flush()
            .with_context(|| format!("writing {}", path.display()))?;
    }
    gt.write(&args.out.join("gt.json"))
        .context("writing gt.json")?;
    let gt_boxes = gt.results.values().map(Vec::len).sum();
    let summary = Summary {
        frames,
        mean_points_per_frame: points
            .into_iter()
            .map(|(k, v)| (k, v as f64 / f64::from(frames)))
            .collect(),
        topic_messages,
        wall_s: started.elapsed().as_secs_f64(),
        simulate_s,
        gt_boxes,
    };
    tracing::info!(
        frames,
        messages = total,
        simulate_s = format!("{:.2}", summary.simulate_s),
        wall_s = format!("{:.2}", summary.wall_s),
        gt_boxes,
        "simulation written"
    );
    for (sensor, mean) in &summary.mean_points_per_frame {
        tracing::info!(sensor = %sensor, mean_points_per_frame = format!("{mean:.0}"), "points");
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_simulation_writes_bag_gt_and_site() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim");
        let args = Args {
            scenario: "t_junction".into(),
            duration_s: 0.3,
            seed: 1,
            out: out.clone(),
            point_labels: true,
            compression: "lz4".into(),
        };
        let s = run(args).unwrap();
        assert_eq!(s.frames, 3);
        assert_eq!(s.topic_messages["/rsu/lidar_se/points"], 3);
        let md = std::fs::read_to_string(out.join("bag/metadata.yaml")).unwrap();
        assert!(
            md.contains("/rsu/lidar_se/points") && md.contains("/tf_static"),
            "{md}"
        );
        let gt = DetectionFile::read(&out.join("gt.json")).unwrap();
        assert_eq!(gt.results.len(), 3);
        let site: rsu_perception::sim::SiteDescription =
            serde_norway::from_str(&std::fs::read_to_string(out.join("site.yaml")).unwrap())
                .unwrap();
        assert_eq!(site.sensors.len(), 1);
        // Per-point labels: one record per frame, as many labels as points.
        let labels = std::fs::read(out.join("point_labels/lidar_se.bin")).unwrap();
        let n0 = u32::from_le_bytes(labels[8..12].try_into().unwrap()) as usize;
        let mean = s.mean_points_per_frame["lidar_se"];
        assert!(
            n0 > 10_000 && (n0 as f64) < mean * 1.5,
            "{n0} vs mean {mean}"
        );
        // Records are self-delimiting: walk all three.
        let mut at = 0;
        for _ in 0..3 {
            let n = u32::from_le_bytes(labels[at + 8..at + 12].try_into().unwrap()) as usize;
            at += 12 + 17 * n;
        }
        assert_eq!(at, labels.len());
    }

    /// Reads a bag with the independent Python reader `rosbags` and prints, per topic, the message
    /// count and (for clouds) the frame id, shape and valid points of each message.
    const ROSBAGS_READER: &str = r#"
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
import numpy as np
store = get_typestore(Stores.ROS2_HUMBLE if sys.argv[2] == "humble" else Stores.ROS2_JAZZY)
with AnyReader([Path(sys.argv[1])], default_typestore=store) as r:
    for c in sorted(r.connections, key=lambda c: c.topic):
        print("topic", c.topic, c.msgtype, c.msgcount)
    for conn, t, raw in r.messages():
        m = r.deserialize(raw, conn.msgtype)
        if conn.topic == "/tf_static":
            for tr in m.transforms:
                print("tf", tr.header.frame_id, tr.child_frame_id)
        else:
            d = np.frombuffer(m.data, dtype=np.uint8).reshape(-1, m.point_step)
            xyz = d[:, :12].copy().view(np.float32)
            print("cloud", conn.topic, m.header.frame_id, m.height, m.width, int(np.any(xyz != 0, axis=1).sum()))
"#;

    #[test]
    fn every_shipped_scenario_writes_a_bag_rosbags_reads_with_expected_topics_and_counts() {
        let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
        if !python.exists() {
            eprintln!(
                "skipped: {} not found (create it from tests/python/requirements.txt to run this interop test)",
                python.display()
            );
            return;
        }
        for (name, _) in rsu_perception::sim::BUILTIN_SCENARIOS {
            let dir = tempfile::tempdir().unwrap();
            let out = dir.path().join(name);
            let args = Args {
                scenario: name.into(),
                duration_s: 0.2,
                seed: 3,
                out: out.clone(),
                point_labels: false,
                compression: "zstd".into(),
            };
            let summary = run(args).unwrap();
            let scenario = Scenario::load(name).unwrap();
            for distro in ["humble", "jazzy"] {
                let res = std::process::Command::new(&python)
                    .arg("-c")
                    .arg(ROSBAGS_READER)
                    .arg(out.join("bag"))
                    .arg(distro)
                    .output()
                    .unwrap();
                let stdout = String::from_utf8_lossy(&res.stdout);
                assert!(
                    res.status.success(),
                    "{name}: rosbags failed: {}",
                    String::from_utf8_lossy(&res.stderr)
                );
                assert!(
                    stdout.contains("topic /tf_static tf2_msgs/msg/TFMessage 1"),
                    "{stdout}"
                );
                for s in &scenario.sensors {
                    assert!(
                        stdout
                            .contains(&format!("topic {} sensor_msgs/msg/PointCloud2 2", s.topic)),
                        "{name}: {stdout}"
                    );
                    assert!(
                        stdout.contains(&format!("tf site {}", s.frame_id)),
                        "{stdout}"
                    );
                    let rows: Vec<&str> = stdout
                        .lines()
                        .filter(|l| l.starts_with(&format!("cloud {} {} ", s.topic, s.frame_id)))
                        .collect();
                    assert_eq!(rows.len(), 2, "{stdout}");
                    let (h, w) = {
                        let p = s.model.pattern();
                        (p.rows, p.cols)
                    };
                    let valid: f64 = rows
                        .iter()
                        .map(|l| {
                            let f: Vec<&str> = l.split_whitespace().collect();
                            assert_eq!(
                                (f[3], f[4]),
                                (h.to_string().as_str(), w.to_string().as_str())
                            );
                            f[5].parse::<f64>().unwrap()
                        })
                        .sum::<f64>()
                        / 2.0;
                    assert_eq!(
                        valid, summary.mean_points_per_frame[&s.name],
                        "{name} {}",
                        s.name
                    );
                }
            }
        }
    }

    #[test]
    fn rejects_a_non_positive_duration() {
        let args = Args {
            scenario: "crossing".into(),
            duration_s: 0.0,
            seed: 1,
            out: PathBuf::from("/nonexistent"),
            point_labels: false,
            compression: "zstd".into(),
        };
        assert!(run(args).unwrap_err().to_string().contains("duration"));
    }
}
