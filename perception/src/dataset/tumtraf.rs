//! The TUMTraf / A9 Intersection dataset on disk: LiDAR frames as `<sec>_<nsec>_<sensor>.pcd` with
//! their ASAM OpenLABEL labels `<sec>_<nsec>_<sensor>.json`, and the dev-kit calibration files
//! `<sensor>.json`, flat in one folder or anywhere below it (the dataset's own
//! `point_clouds/<sensor>/` and `labels_point_clouds/<sensor>/` folders).
//!
//! - Frames: every `.pcd` whose name parses as `<sec>_<nsec>_<sensor>` (the stamp is taken from the
//!   name, in nanoseconds; the PCD has none), in stamp order. A label file belongs to the frame of
//!   the same name.
//! - Sensor poses (sensor -> site): the calibration file's
//!   `transformation_matrix_<sensor>_to_<site>` when there is one, else the sensor's
//!   `pose_wrt_parent` in the labels' `coordinate_systems` (the site is then its parent,
//!   `s110_base` at S110). Both map the sensor's points into the site frame; when both are there
//!   and differ by more than 1 cm or 0.1 degree the import fails, naming both. The labels'
//!   `frame_properties.transforms` are never read (in the published files they are the inverse
//!   of what their names say).
//! - Ground truth: the cuboids of every label file, in the site frame (centre, size as
//!   `[w, l, h]`, the heading of the box's length axis about the site's +z), keyed by the
//!   synchronized frame's token as [`crate::sync`] would group the frames (per sensor in stamp
//!   order; a group takes each sensor's oldest frame within `max_gap_ns` of the earliest, and its
//!   token is the stamp of the first sensor by name). An object labeled in the files of several
//!   sensors of one group (the same uuid) is kept once, from the first sensor by name.
//! - Class mapping: CAR, VAN, TRUCK, TRAILER, BUS and EMERGENCY_VEHICLE are vehicles
//!   (`detection_name: "car"`, the project's merged class); PEDESTRIAN, BICYCLE and MOTORCYCLE
//!   keep their nuScenes names (the evaluation ignores them); OTHER and unknown classes are
//!   counted and left out. `track_id` is the object's uuid, `num_pts` its `num_points` attribute.
//! - Velocity: TUMTraf labels carry none. It is the finite difference of the object's centres in
//!   the neighbouring groups (within 0.3 s on each side); an object seen in one frame only gets 0.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};

use super::Pending;

use crate::labels::{DetectionBox, DetectionFile, VEHICLE};
use crate::openlabel::{self, Document, OpenLabelError};

/// TUMTraf classes that count as vehicles (the project's merged `car` class).
pub const VEHICLE_CLASSES: [&str; 6] =
    ["CAR", "VAN", "TRUCK", "TRAILER", "BUS", "EMERGENCY_VEHICLE"];

/// The detection name of a TUMTraf class, `None` for classes left out (OTHER, unknown).
pub fn detection_name(tumtraf_type: &str) -> Option<&'static str> {
    let t = tumtraf_type.to_ascii_uppercase();
    if VEHICLE_CLASSES.contains(&t.as_str()) {
        return Some(VEHICLE);
    }
    match t.as_str() {
        "PEDESTRIAN" => Some("pedestrian"),
        "BICYCLE" => Some("bicycle"),
        "MOTORCYCLE" => Some("motorcycle"),
        _ => None,
    }
}

/// One LiDAR frame file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameFile {
    /// Stamp from the file name, nanoseconds.
    pub stamp_ns: i64,
    /// Sensor id from the file name (e.g. `s110_lidar_ouster_south`).
    pub sensor: String,
    /// The point cloud.
    pub pcd: PathBuf,
    /// Its OpenLABEL labels, when there are any.
    pub label: Option<PathBuf>,
}

/// What [`scan`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan {
    /// Frames in stamp order (ties by sensor).
    pub frames: Vec<FrameFile>,
    /// Calibration files by sensor.
    pub calibration: BTreeMap<String, PathBuf>,
    /// Label files without a point cloud of the same name.
    pub orphan_labels: Vec<PathBuf>,
}

impl Scan {
    /// Sensor ids, sorted.
    pub fn sensors(&self) -> Vec<String> {
        let mut s: Vec<String> = self.frames.iter().map(|f| f.sensor.clone()).collect();
        s.sort();
        s.dedup();
        s
    }
}

/// A dataset that cannot be imported.
#[derive(Debug, thiserror::Error)]
pub enum TumtrafError {
    /// A file or folder could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// No point cloud file with a TUMTraf name.
    #[error("no <sec>_<nsec>_<sensor>.pcd file under {0}")]
    Empty(PathBuf),
    /// An OpenLABEL file that cannot be used.
    #[error("{path}: {source}")]
    OpenLabel {
        /// The file.
        path: PathBuf,
        /// Why.
        source: OpenLabelError,
    },
    /// A calibration file that cannot be used.
    #[error("{path}: {reason}")]
    Calibration {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// No pose for a sensor, or poses that disagree.
    #[error("sensor {sensor}: {reason}")]
    Pose {
        /// The sensor.
        sensor: String,
        /// Why.
        reason: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TumtrafError + '_ {
    move |source| TumtrafError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// `<sec>_<nsec>_<sensor>` -> (stamp ns, sensor).
pub fn parse_stem(stem: &str) -> Option<(i64, String)> {
    let mut it = stem.splitn(3, '_');
    let (sec, nsec, sensor) = (it.next()?, it.next()?, it.next()?);
    if sec.is_empty()
        || sec.len() > 11
        || nsec.len() != 9
        || sensor.is_empty()
        || !sec.bytes().all(|b| b.is_ascii_digit())
        || !nsec.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let stamp = sec.parse::<i64>().ok()? * 1_000_000_000 + nsec.parse::<i64>().ok()?;
    Some((stamp, sensor.to_string()))
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), TumtrafError> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()
        .map_err(io_err(dir))?;
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out)?;
        } else {
            out.push(p);
        }
    }
    Ok(())
}

/// Finds the frames, labels and calibration files under `src`.
pub fn scan(src: &Path) -> Result<Scan, TumtrafError> {
    let mut files = Vec::new();
    walk(src, &mut files)?;
    let mut pcds = Vec::new();
    let mut labels: BTreeMap<(i64, String), PathBuf> = BTreeMap::new();
    let mut calibration = BTreeMap::new();
    for p in files {
        let (Some(stem), Some(ext)) = (
            p.file_stem().and_then(|s| s.to_str()),
            p.extension().and_then(|s| s.to_str()),
        ) else {
            continue;
        };
        match (ext.to_ascii_lowercase().as_str(), parse_stem(stem)) {
            ("pcd", Some((stamp, sensor))) => pcds.push((stamp, sensor, p.clone())),
            ("json", Some(key)) => {
                labels.insert(key, p.clone());
            }
            ("json", None) => {
                calibration.insert(stem.to_string(), p.clone());
            }
            _ => {}
        }
    }
    if pcds.is_empty() {
        return Err(TumtrafError::Empty(src.to_path_buf()));
    }
    pcds.sort();
    let frames: Vec<FrameFile> = pcds
        .into_iter()
        .map(|(stamp_ns, sensor, pcd)| {
            let label = labels.remove(&(stamp_ns, sensor.clone()));
            FrameFile {
                stamp_ns,
                sensor,
                pcd,
                label,
            }
        })
        .collect();
    // Keep only calibration files of sensors that have frames (other JSON files are not ours).
    let sensors: Vec<String> = frames.iter().map(|f| f.sensor.clone()).collect();
    calibration.retain(|name, _| sensors.contains(name));
    Ok(Scan {
        frames,
        calibration,
        orphan_labels: labels.into_values().collect(),
    })
}

/// Reads one OpenLABEL label file.
pub fn read_labels(path: &Path) -> Result<Document, TumtrafError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    Document::from_slice(&bytes).map_err(|source| TumtrafError::OpenLabel {
        path: path.to_path_buf(),
        source,
    })
}

/// A sensor's pose in the site frame and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorPose {
    /// The site (parent) frame.
    pub site_frame: String,
    /// Maps the sensor's points into the site frame.
    pub site_from_sensor: Isometry3<f64>,
    /// The file it was read from.
    pub source: PathBuf,
}

/// Reads a dev-kit calibration file: `transformation_matrix_<sensor>_to_<site>` (4 rows of 4).
pub fn read_calibration(path: &Path, sensor: &str) -> Result<SensorPose, TumtrafError> {
    let bad = |reason: String| TumtrafError::Calibration {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let v: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| bad(format!("not JSON: {e}")))?;
    let prefix = format!("transformation_matrix_{sensor}_to_");
    let obj = v
        .as_object()
        .ok_or_else(|| bad("not a JSON object".into()))?;
    let (key, m) = obj
        .iter()
        .find(|(k, _)| k.starts_with(&prefix))
        .ok_or_else(|| bad(format!("no key {prefix}<site>")))?;
    let flat: Vec<f64> = m
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|row| row.as_array().cloned().unwrap_or_default())
        .filter_map(|x| x.as_f64())
        .collect();
    let site_from_sensor =
        openlabel::isometry_from_matrix(&flat).map_err(|e| bad(format!("{key}: {e}")))?;
    Ok(SensorPose {
        site_frame: key[prefix.len()..].to_string(),
        site_from_sensor,
        source: path.to_path_buf(),
    })
}

/// The pose of `sensor` in its parent coordinate system as a label file gives it.
pub fn pose_from_labels(doc: &Document, sensor: &str, path: &Path) -> Option<SensorPose> {
    let cs = doc.openlabel.coordinate_systems.get(sensor)?;
    let pose = cs.pose_wrt_parent.as_ref()?.isometry().ok()?;
    (!cs.parent.is_empty()).then(|| SensorPose {
        site_frame: cs.parent.clone(),
        site_from_sensor: pose,
        source: path.to_path_buf(),
    })
}

/// Every sensor's pose in one site frame (see the module docs for the rules).
pub fn sensor_poses(scan: &Scan) -> Result<BTreeMap<String, SensorPose>, TumtrafError> {
    let mut poses = BTreeMap::new();
    for sensor in scan.sensors() {
        let from_calib = match scan.calibration.get(&sensor) {
            Some(p) => Some(read_calibration(p, &sensor)?),
            None => None,
        };
        let label = scan
            .frames
            .iter()
            .filter(|f| f.sensor == sensor)
            .find_map(|f| f.label.as_ref());
        let from_labels = match label {
            Some(p) => pose_from_labels(&read_labels(p)?, &sensor, p),
            None => None,
        };
        let pose = match (from_calib, from_labels) {
            (Some(c), Some(l)) => {
                let d = c.site_from_sensor.inverse() * l.site_from_sensor;
                let (dt, da) = (d.translation.vector.norm(), d.rotation.angle());
                if c.site_frame != l.site_frame || dt > 0.01 || da > 0.1_f64.to_radians() {
                    return Err(TumtrafError::Pose {
                        sensor,
                        reason: format!(
                            "{} ({}) and {} ({}) disagree by {dt:.3} m and {:.2} degrees",
                            c.source.display(),
                            c.site_frame,
                            l.source.display(),
                            l.site_frame,
                            da.to_degrees()
                        ),
                    });
                }
                c
            }
            (Some(c), None) => c,
            (None, Some(l)) => l,
            (None, None) => {
                return Err(TumtrafError::Pose {
                    sensor: sensor.clone(),
                    reason: format!(
                        "no pose: neither a calibration file {sensor}.json nor a label file with \
                         coordinate_systems.{sensor}.pose_wrt_parent"
                    ),
                });
            }
        };
        poses.insert(sensor, pose);
    }
    let sites: Vec<&str> = poses.values().map(|p| p.site_frame.as_str()).collect();
    if let Some(other) = sites.iter().find(|s| **s != sites[0]) {
        return Err(TumtrafError::Pose {
            sensor: "(all)".into(),
            reason: format!(
                "the sensors' poses are in different site frames ({} and {other})",
                sites[0]
            ),
        });
    }
    Ok(poses)
}

/// Groups frames as [`crate::sync::ApproxSync`] groups complete streams: indices into
/// `frames`, each group's token stamp first.
pub fn sync_groups(frames: &[FrameFile], max_gap_ns: i64) -> Vec<(i64, Vec<usize>)> {
    let mut queues: BTreeMap<&str, std::collections::VecDeque<usize>> = BTreeMap::new();
    let mut order: Vec<usize> = (0..frames.len()).collect();
    order.sort_by_key(|&i| (frames[i].stamp_ns, i));
    for i in order {
        queues.entry(&frames[i].sensor).or_default().push_back(i);
    }
    let mut groups = Vec::new();
    while let Some(t0) = queues
        .values()
        .filter_map(|q| q.front().map(|&i| frames[i].stamp_ns))
        .min()
    {
        let mut members = Vec::new();
        for q in queues.values_mut() {
            if let Some(&i) = q.front()
                && frames[i].stamp_ns - t0 <= max_gap_ns
            {
                members.push(i);
                q.pop_front();
            }
        }
        // Queues iterate by sensor name: the first member is the first sensor by name.
        groups.push((frames[members[0]].stamp_ns, members));
    }
    groups
}

/// Counts of what [`ground_truth`] read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GtStats {
    /// Label files read.
    pub label_files: usize,
    /// Boxes written, per detection name.
    pub boxes: BTreeMap<String, usize>,
    /// Objects left out, per TUMTraf class (OTHER, unknown).
    pub left_out: BTreeMap<String, usize>,
    /// Objects seen again in another sensor's file of the same group (kept once).
    pub duplicates: usize,
    /// Frames (groups) without any label file: not in the ground truth.
    pub unlabeled_groups: usize,
}

/// Ground truth of every labeled group in the site frame, keyed by the group token.
pub fn ground_truth(
    scan: &Scan,
    poses: &BTreeMap<String, SensorPose>,
    max_gap_ns: i64,
) -> Result<(DetectionFile, GtStats), TumtrafError> {
    let mut stats = GtStats::default();
    let mut pending: Vec<Pending> = Vec::new();
    let mut labeled_tokens = Vec::new();
    for (token_stamp, members) in sync_groups(&scan.frames, max_gap_ns) {
        let mut seen: Vec<String> = Vec::new();
        let mut labeled = false;
        for &i in &members {
            let f = &scan.frames[i];
            let Some(path) = &f.label else { continue };
            labeled = true;
            stats.label_files += 1;
            let doc = read_labels(path)?;
            for frame in doc.openlabel.frames.values() {
                for (uid, obj) in &frame.objects {
                    let data = &obj.object_data;
                    let class = doc.object_type(uid, data).unwrap_or("").to_string();
                    let Some(name) = detection_name(&class) else {
                        *stats.left_out.entry(class).or_default() += 1;
                        continue;
                    };
                    let Some(cuboid) = data.cuboid.first() else {
                        continue;
                    };
                    if seen.contains(uid) {
                        stats.duplicates += 1;
                        continue;
                    }
                    seen.push(uid.clone());
                    let cp = cuboid.pose().map_err(|source| TumtrafError::OpenLabel {
                        path: path.clone(),
                        source,
                    })?;
                    let cs = cuboid
                        .coordinate_system
                        .as_deref()
                        .or(cuboid.attributes.text("sensor_id"))
                        .unwrap_or(&f.sensor);
                    let site_from_cs = if cs == poses[&f.sensor].site_frame {
                        Isometry3::identity()
                    } else {
                        poses
                            .get(cs)
                            .ok_or_else(|| TumtrafError::Pose {
                                sensor: cs.to_string(),
                                reason: format!(
                                    "{}: object {uid} is in coordinate system {cs}, which has no pose",
                                    path.display()
                                ),
                            })?
                            .site_from_sensor
                    };
                    let pose = site_from_cs * cp.pose;
                    let axis = pose.rotation * Vector3::x();
                    let yaw = axis.y.atan2(axis.x);
                    let t = pose.translation.vector;
                    let num_pts = cuboid
                        .attributes
                        .num("num_points")
                        .filter(|n| *n >= 0.0)
                        .map(|n| n.round() as u32);
                    *stats.boxes.entry(name.to_string()).or_default() += 1;
                    pending.push(Pending {
                        token_stamp,
                        uid: uid.clone(),
                        centre: Point3::from(t),
                        b: DetectionBox {
                            sample_token: DetectionFile::token(token_stamp),
                            translation: [t.x, t.y, t.z],
                            size: [cp.size[1], cp.size[0], cp.size[2]],
                            rotation: DetectionBox::rotation_from_yaw(yaw),
                            velocity: [0.0, 0.0],
                            detection_name: name.to_string(),
                            detection_score: -1.0,
                            attribute_name: String::new(),
                            track_id: Some(uid.clone()),
                            num_pts,
                            category: Some(class.to_ascii_lowercase()),
                            heading_source: None,
                        },
                    });
                }
            }
        }
        if labeled {
            labeled_tokens.push(token_stamp);
        } else {
            stats.unlabeled_groups += 1;
        }
    }
    let gt = super::gt_file("rsu import tumtraf", &labeled_tokens, pending);
    Ok((gt, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::fill_velocities;

    fn frame(stamp_ns: i64, sensor: &str) -> FrameFile {
        FrameFile {
            stamp_ns,
            sensor: sensor.into(),
            pcd: PathBuf::from(format!("{stamp_ns}_{sensor}.pcd")),
            label: None,
        }
    }

    #[test]
    fn names_parse_to_stamp_and_sensor() {
        assert_eq!(
            parse_stem("1646667310_053239541_s110_lidar_ouster_south"),
            Some((1_646_667_310_053_239_541, "s110_lidar_ouster_south".into()))
        );
        assert_eq!(parse_stem("s110_lidar_ouster_south"), None);
        assert_eq!(parse_stem("1646667310_05323954_s110"), None);
        assert_eq!(parse_stem("1646667310_053239541_"), None);
    }

    #[test]
    fn groups_follow_the_sync_rule_and_the_first_sensor_names_the_token() {
        let ms = 1_000_000;
        let frames = vec![
            frame(100 * ms, "south"),
            frame(103 * ms, "north"),
            frame(200 * ms, "south"),
            // north lost a frame at ~200 ms
            frame(300 * ms, "south"),
            frame(301 * ms, "north"),
        ];
        let g = sync_groups(&frames, 50 * ms);
        assert_eq!(
            g,
            vec![
                (103 * ms, vec![1, 0]),
                (200 * ms, vec![2]),
                (301 * ms, vec![4, 3])
            ]
        );
    }

    #[test]
    fn velocity_is_a_difference_over_neighbouring_frames() {
        let mk = |t: i64, x: f64| Pending {
            token_stamp: t,
            uid: "a".into(),
            centre: Point3::new(x, 0.0, 0.0),
            b: DetectionBox {
                sample_token: t.to_string(),
                translation: [x, 0.0, 0.0],
                size: [1.0; 3],
                rotation: [1.0, 0.0, 0.0, 0.0],
                velocity: [9.0, 9.0],
                detection_name: VEHICLE.into(),
                detection_score: -1.0,
                attribute_name: String::new(),
                track_id: None,
                num_pts: None,
                category: None,
                heading_source: None,
            },
        };
        let ms = 1_000_000;
        let mut p = vec![
            mk(0, 0.0),
            mk(100 * ms, 1.0),
            mk(200 * ms, 2.0),
            mk(900 * ms, 5.0),
        ];
        fill_velocities(&mut p);
        let v: Vec<f64> = p.iter().map(|p| p.b.velocity[0]).collect();
        assert_eq!(v, vec![10.0, 10.0, 10.0, 0.0]);
    }
}
