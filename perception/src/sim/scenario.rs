//! Scenario files (`config/scenarios/*.yaml`): site geometry, static objects, signals, lanes with
//! traffic, and sensors. Parsed with `deny_unknown_fields`; [`Scenario::validate`] checks ranges and
//! cross-references and names the offending key.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use super::sensor::LidarModel;

/// The shipped scenarios, embedded in the binary: `(name, yaml)`. The first is the default.
pub const BUILTIN_SCENARIOS: [(&str, &str); 3] = [
    (
        "crossing",
        include_str!("../../../config/scenarios/crossing.yaml"),
    ),
    (
        "t_junction",
        include_str!("../../../config/scenarios/t_junction.yaml"),
    ),
    (
        "busy_crossing",
        include_str!("../../../config/scenarios/busy_crossing.yaml"),
    ),
];

/// Name of the default scenario (a 4-way crossing with 2 LiDARs).
pub const DEFAULT_SCENARIO: &str = "crossing";

/// Errors loading or checking a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The YAML does not match the schema (unknown key, wrong type, ...).
    #[error("scenario `{source_name}`: {source}")]
    Yaml {
        /// Where the text came from.
        source_name: String,
        /// The parser's error (names the key, line and column).
        source: serde_norway::Error,
    },
    /// The file could not be read.
    #[error("scenario file `{path}`: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A value is out of range or refers to something that does not exist.
    #[error("scenario `{scenario}`: key `{key}`: {reason}")]
    Invalid {
        /// The scenario name.
        scenario: String,
        /// The offending key path, e.g. `lanes[2].signal`.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// Neither a shipped scenario name nor a readable file.
    #[error(
        "unknown scenario `{0}` (shipped: crossing, t_junction, busy_crossing; or give a file path)"
    )]
    Unknown(String),
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (used in logs and site.yaml).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Name of the site (fixed) frame: z up, intersection centre at the origin.
    #[serde(default = "default_site_frame")]
    pub site_frame: String,
    /// Stamp of the first frame's sweep start, nanoseconds since the epoch.
    #[serde(default = "default_start_stamp")]
    pub start_stamp_ns: i64,
    /// Traffic is simulated this long before the first frame so the scene starts populated, seconds.
    #[serde(default = "default_warmup")]
    pub warmup_s: f64,
    /// Objects move during the sweep (each point sees its object at the point's own time), as in a
    /// real spinning LiDAR. Ground-truth boxes are at the frame stamp.
    #[serde(default = "default_true")]
    pub sweep_motion: bool,
    /// The ground surface.
    #[serde(default)]
    pub ground: GroundSpec,
    /// Static scene objects, each a one-key map (`- building: {...}`).
    #[serde(default, with = "serde_norway::with::singleton_map_recursive")]
    pub statics: Vec<StaticSpec>,
    /// Traffic signals the lanes refer to.
    #[serde(default)]
    pub signals: Vec<SignalSpec>,
    /// Lanes, sidewalks and bike paths with their traffic.
    #[serde(default)]
    pub lanes: Vec<LaneSpec>,
    /// The LiDARs.
    pub sensors: Vec<SensorSpec>,
}

fn default_site_frame() -> String {
    "site".into()
}
fn default_start_stamp() -> i64 {
    1_700_000_000_000_000_000
}
fn default_warmup() -> f64 {
    60.0
}
fn default_true() -> bool {
    true
}

/// Ground `z = z0_m + slope_x * x + slope_y * y`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundSpec {
    /// Height at the origin, metres.
    #[serde(default)]
    pub z0_m: f64,
    /// dz/dx (gentle: |slope| <= 0.1).
    #[serde(default)]
    pub slope_x: f64,
    /// dz/dy (gentle: |slope| <= 0.1).
    #[serde(default)]
    pub slope_y: f64,
}

/// A static object; positions are on the ground (z from the ground plane).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum StaticSpec {
    /// A solid block (building); `size_m` = `[length along yaw, width, height]`.
    Building {
        /// Centre of the footprint `[x, y]`, metres.
        center_m: [f64; 2],
        /// `[l, w, h]`, metres.
        size_m: [f64; 3],
        /// Yaw, degrees.
        #[serde(default)]
        yaw_deg: f64,
    },
    /// A thin wall or fence.
    Wall {
        /// Start `[x, y]`, metres.
        from_m: [f64; 2],
        /// End `[x, y]`, metres.
        to_m: [f64; 2],
        /// Height, metres.
        height_m: f64,
        /// Thickness, metres.
        #[serde(default = "default_wall_thickness")]
        thickness_m: f64,
    },
    /// A bus stop shelter: roof, back wall and two side panels.
    Shelter {
        /// Centre `[x, y]`, metres.
        center_m: [f64; 2],
        /// Yaw of its long side, degrees (the open side faces +90 deg from it).
        #[serde(default)]
        yaw_deg: f64,
        /// Length, metres.
        #[serde(default = "default_shelter_length")]
        length_m: f64,
    },
    /// A pole (street light, traffic light), optionally with a horizontal arm at the top.
    Pole {
        /// Position `[x, y]`, metres.
        xy_m: [f64; 2],
        /// Height, metres.
        height_m: f64,
        /// Radius, metres.
        #[serde(default = "default_pole_radius")]
        radius_m: f64,
        /// Arm length, metres (0 = none).
        #[serde(default)]
        arm_m: f64,
        /// Arm direction, degrees.
        #[serde(default)]
        arm_yaw_deg: f64,
    },
    /// A tree: trunk cylinder and a box crown.
    Tree {
        /// Position `[x, y]`, metres.
        xy_m: [f64; 2],
        /// Total height, metres.
        #[serde(default = "default_tree_height")]
        height_m: f64,
        /// Crown width, metres.
        #[serde(default = "default_crown")]
        crown_m: f64,
    },
    /// A parked vehicle (in the ground truth with zero velocity).
    Parked {
        /// Vehicle class.
        class: VehicleClass,
        /// Centre `[x, y]`, metres.
        center_m: [f64; 2],
        /// Heading, degrees.
        #[serde(default)]
        yaw_deg: f64,
        /// Probability that the bay holds its vehicle in a recording (drawn per seed): recordings
        /// of one site on different days do not find every bay taken. 1: always there.
        #[serde(default = "default_occupancy")]
        occupancy: f64,
        /// How differently the vehicle is parked from one recording to the next (per seed): its
        /// centre moves by up to this along and across its heading, metres, and its heading by
        /// up to `10 * jitter_m` degrees. 0: always at `center_m`, `yaw_deg`.
        #[serde(default)]
        jitter_m: f64,
    },
}

fn default_occupancy() -> f64 {
    1.0
}
fn default_wall_thickness() -> f64 {
    0.3
}
fn default_shelter_length() -> f64 {
    4.0
}
fn default_pole_radius() -> f64 {
    0.12
}
fn default_tree_height() -> f64 {
    7.0
}
fn default_crown() -> f64 {
    4.0
}

/// Classes of moving (and parked) road users.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleClass {
    /// Passenger car, 4.5 x 1.8 x 1.5 m.
    Car,
    /// Van, 5.2 x 2.0 x 2.2 m.
    Van,
    /// Rigid truck, 8 x 2.5 x 3.2 m.
    Truck,
    /// City bus, 12 x 2.55 x 3.2 m.
    Bus,
    /// Semi: tractor plus a 13.6 m trailer (two ground-truth objects).
    Semi,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist (bicycle with rider).
    Cyclist,
}

/// A fixed-time traffic signal: green for `green_s`, amber for `amber_s`, red for the rest of the
/// cycle, shifted by `offset_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalSpec {
    /// Name lanes refer to.
    pub name: String,
    /// Cycle length, seconds.
    pub cycle_s: f64,
    /// Green time, seconds.
    pub green_s: f64,
    /// Amber time, seconds.
    #[serde(default = "default_amber")]
    pub amber_s: f64,
    /// Phase offset, seconds.
    #[serde(default)]
    pub offset_s: f64,
}

fn default_amber() -> f64 {
    3.0
}

/// A lane: a polyline road users follow from its first to its last point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneSpec {
    /// Name (logs only).
    pub name: String,
    /// Waypoints `[x, y]`, metres; corners are rounded with `turn_radius_m`.
    pub points_m: Vec<[f64; 2]>,
    /// Radius of the arcs that round the corners, metres.
    #[serde(default = "default_turn_radius")]
    pub turn_radius_m: f64,
    /// Speed limit, m/s (0 < v <= 15).
    pub speed_mps: f64,
    /// Distance along the lane of its stop line, metres (needs `signal`).
    #[serde(default)]
    pub stop_at_m: Option<f64>,
    /// Signal controlling the stop line.
    #[serde(default)]
    pub signal: Option<String>,
    /// Mean arrivals per minute (Poisson).
    pub spawn_per_min: f64,
    /// Relative weights of the classes spawned on this lane.
    pub mix: Vec<MixEntry>,
    /// Gap a queued road user leaves to the one ahead, metres (overrides the class's driver; real
    /// queues of buses and trucks stand 1-3 m apart).
    #[serde(default)]
    pub standstill_gap_m: Option<f64>,
}

fn default_turn_radius() -> f64 {
    8.0
}

/// One class and its weight in a lane's mix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixEntry {
    /// The class.
    pub class: VehicleClass,
    /// Relative weight (> 0).
    pub weight: f64,
}

/// A LiDAR and where it is mounted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Unique name.
    pub name: String,
    /// Beam pattern.
    pub model: LidarModel,
    /// Position in the site frame, metres (mounted about 5-8 m high).
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw in degrees (site_from_sensor = Rz(yaw) Ry(pitch) Rx(roll); positive pitch
    /// tilts the sensor's x axis down).
    pub rpy_deg: [f64; 3],
    /// PointCloud2 topic (absolute).
    pub topic: String,
    /// Sensor frame id of its clouds.
    pub frame_id: String,
    /// Sweep start offset from the frame time, nanoseconds (0: all sensors synchronised).
    #[serde(default)]
    pub stamp_offset_ns: i64,
    /// Overrides the model's 1-sigma range noise, metres.
    #[serde(default)]
    pub range_noise_m: Option<f64>,
    /// Overrides the model's dropout probability (0..1).
    #[serde(default)]
    pub dropout: Option<f64>,
}

impl Scenario {
    /// Parses a scenario from YAML text and validates it.
    pub fn from_yaml(text: &str, source_name: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = serde_norway::from_str(text).map_err(|source| ScenarioError::Yaml {
            source_name: source_name.to_string(),
            source,
        })?;
        s.validate()?;
        Ok(s)
    }

    /// A shipped scenario by name, or a YAML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some((name, text)) = BUILTIN_SCENARIOS.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_yaml(text, name);
        }
        let path = std::path::Path::new(name_or_path);
        if !path.exists() {
            return Err(ScenarioError::Unknown(name_or_path.to_string()));
        }
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: name_or_path.to_string(),
            source,
        })?;
        Self::from_yaml(&text, name_or_path)
    }

    /// Range and cross-reference checks; the error names the key.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |key: String, reason: &str| ScenarioError::Invalid {
            scenario: self.name.clone(),
            key,
            reason: reason.to_string(),
        };
        if !(0.0..=600.0).contains(&self.warmup_s) {
            return Err(bad("warmup_s".into(), "must be in 0..=600"));
        }
        if self.ground.slope_x.abs() > 0.1 || self.ground.slope_y.abs() > 0.1 {
            return Err(bad(
                "ground.slope_x/slope_y".into(),
                "gentle slopes only: |slope| <= 0.1",
            ));
        }
        if self.sensors.is_empty() {
            return Err(bad("sensors".into(), "at least one sensor is needed"));
        }
        let mut names = BTreeSet::new();
        for (i, s) in self.sensors.iter().enumerate() {
            if !names.insert(s.name.as_str()) {
                return Err(bad(format!("sensors[{i}].name"), "duplicate sensor name"));
            }
            if !s.topic.starts_with('/') {
                return Err(bad(
                    format!("sensors[{i}].topic"),
                    "topic names must be absolute",
                ));
            }
            if s.frame_id.is_empty() || s.frame_id == self.site_frame {
                return Err(bad(
                    format!("sensors[{i}].frame_id"),
                    "must be non-empty and differ from site_frame",
                ));
            }
            if !(0.5..=30.0).contains(&s.xyz_m[2]) {
                return Err(bad(
                    format!("sensors[{i}].xyz_m"),
                    "mounting height must be 0.5..=30 m",
                ));
            }
            if s.stamp_offset_ns.abs() >= super::sensor::SWEEP_PERIOD_NS {
                return Err(bad(
                    format!("sensors[{i}].stamp_offset_ns"),
                    "must be within one sweep (100 ms)",
                ));
            }
            if s.range_noise_m.is_some_and(|n| !(0.0..=0.5).contains(&n)) {
                return Err(bad(
                    format!("sensors[{i}].range_noise_m"),
                    "must be in 0..=0.5",
                ));
            }
            if s.dropout.is_some_and(|d| !(0.0..1.0).contains(&d)) {
                return Err(bad(format!("sensors[{i}].dropout"), "must be in 0..1"));
            }
        }
        for (i, s) in self.statics.iter().enumerate() {
            if let StaticSpec::Parked {
                occupancy,
                jitter_m,
                ..
            } = *s
            {
                if !(0.0..=1.0).contains(&occupancy) {
                    return Err(bad(format!("statics[{i}].occupancy"), "must be in 0..=1"));
                }
                if !(0.0..=2.0).contains(&jitter_m) {
                    return Err(bad(format!("statics[{i}].jitter_m"), "must be in 0..=2"));
                }
            }
        }
        let signals: BTreeSet<&str> = self.signals.iter().map(|s| s.name.as_str()).collect();
        for (i, s) in self.signals.iter().enumerate() {
            if s.cycle_s <= 0.0
                || s.green_s < 0.0
                || s.amber_s < 0.0
                || s.green_s + s.amber_s > s.cycle_s
            {
                return Err(bad(
                    format!("signals[{i}]"),
                    "need cycle_s > 0 and 0 <= green_s + amber_s <= cycle_s",
                ));
            }
        }
        for (i, l) in self.lanes.iter().enumerate() {
            if l.points_m.len() < 2 {
                return Err(bad(
                    format!("lanes[{i}].points_m"),
                    "a lane needs at least 2 points",
                ));
            }
            if !(l.speed_mps > 0.0 && l.speed_mps <= 15.0) {
                return Err(bad(format!("lanes[{i}].speed_mps"), "must be in (0, 15]"));
            }
            if l.spawn_per_min < 0.0 || l.spawn_per_min > 120.0 {
                return Err(bad(
                    format!("lanes[{i}].spawn_per_min"),
                    "must be in 0..=120",
                ));
            }
            if l.turn_radius_m < 0.5 {
                return Err(bad(format!("lanes[{i}].turn_radius_m"), "must be >= 0.5"));
            }
            if l.standstill_gap_m
                .is_some_and(|g| !(0.5..=10.0).contains(&g))
            {
                return Err(bad(
                    format!("lanes[{i}].standstill_gap_m"),
                    "must be in 0.5..=10",
                ));
            }
            if l.mix.is_empty() || l.mix.iter().any(|m| m.weight <= 0.0) {
                return Err(bad(
                    format!("lanes[{i}].mix"),
                    "needs at least one class, weights > 0",
                ));
            }
            match (&l.signal, l.stop_at_m) {
                (Some(sig), Some(_)) if !signals.contains(sig.as_str()) => {
                    return Err(bad(format!("lanes[{i}].signal"), "no signal of that name"));
                }
                (Some(_), None) => {
                    return Err(bad(
                        format!("lanes[{i}].stop_at_m"),
                        "a signal needs a stop line",
                    ));
                }
                (None, Some(_)) => {
                    return Err(bad(
                        format!("lanes[{i}].signal"),
                        "a stop line needs a signal",
                    ));
                }
                _ => {}
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_parses_and_validates() {
        for (name, text) in BUILTIN_SCENARIOS {
            let s = Scenario::from_yaml(text, name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.name, name);
            assert!(!s.lanes.is_empty());
        }
        let n: Vec<usize> = BUILTIN_SCENARIOS
            .iter()
            .map(|(n, _)| Scenario::load(n).map(|s| s.sensors.len()).unwrap_or(0))
            .collect();
        assert_eq!(n, vec![2, 1, 3]);
    }

    #[test]
    fn unknown_key_is_rejected_and_named() {
        let text = "name: x\nsensors: []\nsenzors: []\n";
        let e = Scenario::from_yaml(text, "t").unwrap_err().to_string();
        assert!(e.contains("senzors"), "{e}");
    }

    #[test]
    fn bad_signal_reference_names_the_lane_key() {
        let text = r#"
name: x
sensors:
  - {name: a, model: os1-64-1024, xyz_m: [0, 0, 6], rpy_deg: [0, 10, 0], topic: /a, frame_id: a}
lanes:
  - {name: l, points_m: [[0, 0], [10, 0]], speed_mps: 10, stop_at_m: 5, signal: nope,
     spawn_per_min: 1, mix: [{class: car, weight: 1}]}
"#;
        let e = Scenario::from_yaml(text, "t").unwrap_err().to_string();
        assert!(e.contains("lanes[0].signal"), "{e}");
    }

    #[test]
    fn statics_use_one_key_maps() {
        let text = r#"
name: x
sensors:
  - {name: a, model: vlp-32c, xyz_m: [0, 0, 6], rpy_deg: [0, 10, 0], topic: /a, frame_id: a}
statics:
  - building: {center_m: [20, 20], size_m: [10, 10, 12]}
  - pole: {xy_m: [5, 5], height_m: 6, arm_m: 3}
  - parked: {class: van, center_m: [10, -8]}
"#;
        let s = Scenario::from_yaml(text, "t").unwrap();
        assert_eq!(s.statics.len(), 3);
        assert!(matches!(
            s.statics[2],
            StaticSpec::Parked {
                class: VehicleClass::Van,
                ..
            }
        ));
    }
}
