//! V2X-Sim 2.0 on disk: nuScenes-style tables (`scene`, `sample`, `sample_data`, `sensor`,
//! `calibrated_sensor`, `ego_pose`, `sample_annotation`, `instance`, `category` as JSON arrays in
//! one folder, e.g. `v2.0/` or `v2.0-mini/`) and the LiDAR files they name (`sweeps/LIDAR_TOP_id_0/
//! *.pcd.bin`, float32 rows of x, y, z, intensity, ring as nuScenes' `LidarPointCloud` reads them),
//! paths relative to the folder above the tables.
//!
//! - The road-side unit is agent 0: channel `LIDAR_TOP_id_0` (the connected vehicles are
//!   `LIDAR_TOP_id_1..`; they move, so they cannot be sensors on a /tf_static tree and are not
//!   imported).
//! - Frames: the RSU channel's key frames (the samples, which carry the annotations), or every
//!   sweep with `all_sweeps`, in stamp order (`timestamp` is in microseconds), of every scene or of
//!   the named ones.
//! - Site frame `rsu_site`: the RSU's ego frame (its `ego_pose` of the first frame; an RSU does not
//!   move). The LiDAR's pose in it is the calibrated sensor's (`ego -> lidar`); a later frame whose
//!   ego pose moved by more than 1 cm is an error.
//! - Ground truth: the samples' annotations (global frame) moved into the site frame: centre,
//!   `size` (nuScenes `w, l, h`), the heading of the box's length axis, `num_pts` from
//!   `num_lidar_pts`, `track_id` the instance token, keyed by the frame stamp. Classes: every
//!   `vehicle.*` except bicycles and motorcycles is `car` (the project's merged class),
//!   `vehicle.bicycle` / `vehicle.motorcycle` keep those names, `human.pedestrian.*` is
//!   `pedestrian`, the rest is counted and left out. Velocity: the finite difference of one
//!   instance's centres over neighbouring frames (nuScenes' `box_velocity` does the same).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::{Pending, gt_file};
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};

/// The RSU's LiDAR channel.
pub const RSU_CHANNEL: &str = "LIDAR_TOP_id_0";
/// The site frame of an import.
pub const SITE_FRAME: &str = "rsu_site";

#[derive(Debug, Clone, Deserialize)]
struct Scene {
    token: String,
    name: String,
}

#[derive(Debug, Clone, Deserialize)]
struct Sample {
    token: String,
    scene_token: String,
}

#[derive(Debug, Clone, Deserialize)]
struct SampleData {
    token: String,
    sample_token: String,
    ego_pose_token: String,
    calibrated_sensor_token: String,
    timestamp: i64,
    is_key_frame: bool,
    filename: String,
}

#[derive(Debug, Clone, Deserialize)]
struct Sensor {
    token: String,
    channel: String,
}

#[derive(Debug, Clone, Deserialize)]
struct CalibratedSensor {
    token: String,
    sensor_token: String,
    translation: [f64; 3],
    rotation: [f64; 4],
}

#[derive(Debug, Clone, Deserialize)]
struct EgoPose {
    token: String,
    translation: [f64; 3],
    rotation: [f64; 4],
}

#[derive(Debug, Clone, Deserialize)]
struct SampleAnnotation {
    sample_token: String,
    instance_token: String,
    translation: [f64; 3],
    size: [f64; 3],
    rotation: [f64; 4],
    #[serde(default)]
    num_lidar_pts: Option<i64>,
}

#[derive(Debug, Clone, Deserialize)]
struct Instance {
    token: String,
    category_token: String,
}

#[derive(Debug, Clone, Deserialize)]
struct Category {
    token: String,
    name: String,
}

/// A dataset that cannot be imported.
#[derive(Debug, thiserror::Error)]
pub enum V2xSimError {
    /// A file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A table that is not what nuScenes' schema says.
    #[error("{path}: {message}")]
    Table {
        /// The table file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// No table folder under the source.
    #[error("no folder with sample_data.json at or below {0} (the tables of V2X-Sim, e.g. v2.0/)")]
    NoTables(PathBuf),
    /// A record points at another that is not there, or the RSU moved.
    #[error("{0}")]
    Inconsistent(String),
}

/// One RSU frame to import.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The LiDAR file.
    pub file: PathBuf,
    /// Whether it is a key frame (with annotations).
    pub key_frame: bool,
    /// Its sample (key frames) or the sample it precedes.
    pub sample_token: String,
    /// The scene's name.
    pub scene: String,
}

/// The loaded tables.
#[derive(Debug, Clone)]
pub struct V2xSim {
    dataroot: PathBuf,
    scenes: BTreeMap<String, Scene>,
    samples: BTreeMap<String, Sample>,
    sample_data: Vec<SampleData>,
    sensors: BTreeMap<String, Sensor>,
    calibrated: BTreeMap<String, CalibratedSensor>,
    ego: BTreeMap<String, EgoPose>,
    annotations: Vec<SampleAnnotation>,
    instances: BTreeMap<String, Instance>,
    categories: BTreeMap<String, Category>,
}

fn by_token<T>(v: Vec<T>, key: fn(&T) -> String) -> BTreeMap<String, T> {
    v.into_iter().map(|t| (key(&t), t)).collect()
}

fn find_tables(src: &Path) -> Option<PathBuf> {
    if src.join("sample_data.json").is_file() {
        return Some(src.to_path_buf());
    }
    let mut subs: Vec<PathBuf> = std::fs::read_dir(src)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subs.sort();
    subs.into_iter()
        .find(|p| p.join("sample_data.json").is_file())
}

fn read_table<T: for<'de> Deserialize<'de>>(dir: &Path, name: &str) -> Result<Vec<T>, V2xSimError> {
    let path = dir.join(format!("{name}.json"));
    let bytes = std::fs::read(&path).map_err(|source| V2xSimError::Io {
        path: path.clone(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| V2xSimError::Table {
        path,
        message: e.to_string(),
    })
}

fn pose(t: [f64; 3], q_wxyz: [f64; 4]) -> Result<Isometry3<f64>, V2xSimError> {
    let [w, x, y, z] = q_wxyz;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !n.is_finite() || n <= 1e-6 || t.iter().any(|v| !v.is_finite()) {
        return Err(V2xSimError::Inconsistent(format!(
            "pose {t:?} / {q_wxyz:?} is not a rigid transform"
        )));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The detection name of a nuScenes category, `None` for classes left out.
pub fn detection_name(category: &str) -> Option<&'static str> {
    match category {
        "vehicle.bicycle" => Some("bicycle"),
        "vehicle.motorcycle" => Some("motorcycle"),
        c if c.starts_with("vehicle.") => Some(VEHICLE),
        c if c.starts_with("human.pedestrian") => Some("pedestrian"),
        _ => None,
    }
}

impl V2xSim {
    /// Loads the tables found at or one level below `src`.
    pub fn load(src: &Path) -> Result<Self, V2xSimError> {
        let dir = find_tables(src).ok_or_else(|| V2xSimError::NoTables(src.to_path_buf()))?;
        let dataroot = dir.parent().map_or_else(|| dir.clone(), Path::to_path_buf);
        let scenes: Vec<Scene> = read_table(&dir, "scene")?;
        let samples: Vec<Sample> = read_table(&dir, "sample")?;
        let sensors: Vec<Sensor> = read_table(&dir, "sensor")?;
        let calibrated: Vec<CalibratedSensor> = read_table(&dir, "calibrated_sensor")?;
        let ego: Vec<EgoPose> = read_table(&dir, "ego_pose")?;
        let instances: Vec<Instance> = read_table(&dir, "instance")?;
        let categories: Vec<Category> = read_table(&dir, "category")?;
        Ok(Self {
            dataroot,
            scenes: by_token(scenes, |s| s.token.clone()),
            samples: by_token(samples, |s| s.token.clone()),
            sample_data: read_table(&dir, "sample_data")?,
            sensors: by_token(sensors, |s| s.token.clone()),
            calibrated: by_token(calibrated, |s| s.token.clone()),
            ego: by_token(ego, |s| s.token.clone()),
            annotations: read_table(&dir, "sample_annotation")?,
            instances: by_token(instances, |s| s.token.clone()),
            categories: by_token(categories, |s| s.token.clone()),
        })
    }

    /// Scene names, sorted.
    pub fn scene_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.scenes.values().map(|s| s.name.clone()).collect();
        v.sort();
        v
    }

    fn missing(what: &str, token: &str) -> V2xSimError {
        V2xSimError::Inconsistent(format!("{what} {token} is referenced but not in its table"))
    }

    /// The RSU frames (key frames only unless `all_sweeps`) of `scenes` (empty: all), in stamp
    /// order, and the LiDAR's pose in the site frame.
    pub fn rsu_frames(
        &self,
        scenes: &[String],
        all_sweeps: bool,
    ) -> Result<(Vec<Frame>, Isometry3<f64>), V2xSimError> {
        let mut frames = Vec::new();
        let mut site: Option<(Isometry3<f64>, Isometry3<f64>)> = None; // global_from_ego, ego_from_lidar
        let mut records: Vec<&SampleData> = self
            .sample_data
            .iter()
            .filter(|d| all_sweeps || d.is_key_frame)
            .collect();
        records.sort_by_key(|d| (d.timestamp, d.token.clone()));
        for d in records {
            let cal = self
                .calibrated
                .get(&d.calibrated_sensor_token)
                .ok_or_else(|| Self::missing("calibrated_sensor", &d.calibrated_sensor_token))?;
            let sensor = self
                .sensors
                .get(&cal.sensor_token)
                .ok_or_else(|| Self::missing("sensor", &cal.sensor_token))?;
            if sensor.channel != RSU_CHANNEL {
                continue;
            }
            let sample = self
                .samples
                .get(&d.sample_token)
                .ok_or_else(|| Self::missing("sample", &d.sample_token))?;
            let scene = self
                .scenes
                .get(&sample.scene_token)
                .ok_or_else(|| Self::missing("scene", &sample.scene_token))?;
            if !scenes.is_empty() && !scenes.contains(&scene.name) {
                continue;
            }
            let e = self
                .ego
                .get(&d.ego_pose_token)
                .ok_or_else(|| Self::missing("ego_pose", &d.ego_pose_token))?;
            let global_from_ego = pose(e.translation, e.rotation)?;
            let ego_from_lidar = pose(cal.translation, cal.rotation)?;
            match &site {
                None => site = Some((global_from_ego, ego_from_lidar)),
                Some((g, l)) => {
                    let moved = (g.inverse() * global_from_ego).translation.vector.norm();
                    let recal = (l.inverse() * ego_from_lidar).translation.vector.norm();
                    if moved > 0.01 || recal > 0.01 {
                        return Err(V2xSimError::Inconsistent(format!(
                            "the RSU ({RSU_CHANNEL}) moves: sample_data {} is {moved:.3} m from the first frame's pose (LiDAR {recal:.3} m); import one scene at a time (--scene)",
                            d.token
                        )));
                    }
                }
            }
            frames.push(Frame {
                stamp_ns: d.timestamp * 1000,
                file: self.dataroot.join(&d.filename),
                key_frame: d.is_key_frame,
                sample_token: d.sample_token.clone(),
                scene: scene.name.clone(),
            });
        }
        let Some((_, ego_from_lidar)) = site else {
            return Err(V2xSimError::Inconsistent(format!(
                "no {RSU_CHANNEL} frame{} (scenes: {})",
                if scenes.is_empty() {
                    String::new()
                } else {
                    format!(" in {scenes:?}")
                },
                self.scene_names().join(", ")
            )));
        };
        Ok((frames, ego_from_lidar))
    }

    /// The site frame's pose in the global frame (the RSU's first ego pose of `frames`).
    fn global_from_site(&self, frames: &[Frame]) -> Result<Isometry3<f64>, V2xSimError> {
        let first = frames
            .first()
            .ok_or_else(|| V2xSimError::Inconsistent("no frame".into()))?;
        let d = self
            .sample_data
            .iter()
            .find(|d| d.timestamp * 1000 == first.stamp_ns && d.sample_token == first.sample_token)
            .ok_or_else(|| Self::missing("sample_data of stamp", &first.stamp_ns.to_string()))?;
        let e = self
            .ego
            .get(&d.ego_pose_token)
            .ok_or_else(|| Self::missing("ego_pose", &d.ego_pose_token))?;
        pose(e.translation, e.rotation)
    }

    /// Ground truth of the key frames among `frames`, in the site frame, and the classes left
    /// out with their counts.
    pub fn ground_truth(
        &self,
        frames: &[Frame],
    ) -> Result<(DetectionFile, BTreeMap<String, usize>), V2xSimError> {
        let site_from_global = self.global_from_site(frames)?.inverse();
        let mut by_sample: BTreeMap<&str, Vec<&SampleAnnotation>> = BTreeMap::new();
        for a in &self.annotations {
            by_sample
                .entry(a.sample_token.as_str())
                .or_default()
                .push(a);
        }
        let mut pending = Vec::new();
        let mut tokens = Vec::new();
        let mut left_out: BTreeMap<String, usize> = BTreeMap::new();
        for f in frames.iter().filter(|f| f.key_frame) {
            tokens.push(f.stamp_ns);
            for a in by_sample.get(f.sample_token.as_str()).into_iter().flatten() {
                let inst = self
                    .instances
                    .get(&a.instance_token)
                    .ok_or_else(|| Self::missing("instance", &a.instance_token))?;
                let cat = self
                    .categories
                    .get(&inst.category_token)
                    .ok_or_else(|| Self::missing("category", &inst.category_token))?;
                let Some(name) = detection_name(&cat.name) else {
                    *left_out.entry(cat.name.clone()).or_default() += 1;
                    continue;
                };
                let p = site_from_global * pose(a.translation, a.rotation)?;
                let axis = p.rotation * Vector3::x();
                let t = p.translation.vector;
                pending.push(Pending {
                    token_stamp: f.stamp_ns,
                    uid: a.instance_token.clone(),
                    centre: Point3::from(t),
                    b: DetectionBox {
                        sample_token: DetectionFile::token(f.stamp_ns),
                        translation: [t.x, t.y, t.z],
                        size: a.size,
                        rotation: DetectionBox::rotation_from_yaw(axis.y.atan2(axis.x)),
                        velocity: [0.0, 0.0],
                        detection_name: name.into(),
                        detection_score: -1.0,
                        attribute_name: String::new(),
                        track_id: Some(a.instance_token.clone()),
                        num_pts: a.num_lidar_pts.and_then(|n| u32::try_from(n).ok()),
                        category: Some(cat.name.clone()),
                        heading_source: None,
                    },
                });
            }
        }
        Ok((gt_file("rsu import v2x-sim", &tokens, pending), left_out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_map_to_the_merged_vehicle_class() {
        assert_eq!(detection_name("vehicle.car"), Some(VEHICLE));
        assert_eq!(detection_name("vehicle.emergency.police"), Some(VEHICLE));
        assert_eq!(detection_name("vehicle.bicycle"), Some("bicycle"));
        assert_eq!(detection_name("human.pedestrian.adult"), Some("pedestrian"));
        assert_eq!(detection_name("movable_object.barrier"), None);
    }
}
