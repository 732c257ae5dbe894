//! Label and ground-truth files in the nuScenes detection-results JSON format (DESIGN.md contract).
//!
//! `{"meta": {...}, "results": {sample_token: [box, ...]}}`; `sample_token` is the synchronized
//! frame's stamp in integer nanoseconds as a decimal string. Extra per-box keys (`track_id`,
//! `num_pts`) are allowed and preserved.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// The merged vehicle class name: every wheeled vehicle is labelled `car`.
pub const VEHICLE: &str = "car";

/// One box of a nuScenes detection-results file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionBox {
    /// Frame stamp in integer nanoseconds, decimal.
    pub sample_token: String,
    /// Box centre `[x, y, z]` in the site frame, metres.
    pub translation: [f64; 3],
    /// `[width, length, height]`, metres (nuScenes order: w, l, h).
    pub size: [f64; 3],
    /// Orientation quaternion `[w, x, y, z]` (site frame; yaw about +z for our boxes).
    pub rotation: [f64; 4],
    /// Velocity `[vx, vy]` in the site frame, m/s.
    pub velocity: [f64; 2],
    /// Class name (`car` for every wheeled vehicle, `pedestrian`, `bicycle`, ...).
    pub detection_name: String,
    /// Confidence in 0..1 (GT boxes carry -1 or 1; ignored for GT).
    #[serde(default = "default_score")]
    pub detection_score: f64,
    /// nuScenes attribute (empty when none).
    #[serde(default)]
    pub attribute_name: String,
    /// Track id, when known (GT always, refined labels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<String>,
    /// Number of LiDAR points inside the box, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_pts: Option<u32>,
    /// Fine class of a GT object (`car`, `van`, `truck`, `bus`, `tractor`, `trailer`, ...), when
    /// the source knows it; `rsu eval` reports recall per category.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<String>,
    /// What a label's heading (not modulo pi) rests on, when its writer says: `motion` (the
    /// object's own travel), `shape` (its body), `traffic` (the lane it stands in or the traffic
    /// beside it) or `none` (only the box's axis: the heading may be reversed). `rsu eval`
    /// reports the orientation error per source.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_source: Option<String>,
}

fn default_score() -> f64 {
    -1.0
}

impl DetectionBox {
    /// Heading (yaw about +z, radians) of the box's rotation quaternion.
    pub fn yaw(&self) -> f64 {
        let [w, x, y, z] = self.rotation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// The `[w, x, y, z]` quaternion of a rotation by `yaw` about +z.
    pub fn rotation_from_yaw(yaw: f64) -> [f64; 4] {
        let h = 0.5 * yaw;
        [h.cos(), 0.0, 0.0, h.sin()]
    }
}

/// A whole detection-results (or GT) file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionFile {
    /// Free-form metadata (nuScenes uses `use_lidar`, ... flags).
    #[serde(default)]
    pub meta: BTreeMap<String, serde_json::Value>,
    /// Boxes per sample token; every frame of the sequence has a key, possibly with no boxes.
    pub results: BTreeMap<String, Vec<DetectionBox>>,
}

/// Errors reading or writing a detection file.
#[derive(Debug, thiserror::Error)]
pub enum LabelsError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file has a bare `NaN`, `Infinity` or `-Infinity` (Python's `json.dumps` writes them;
    /// JSON has no such numbers and serde_json's own message does not say so).
    #[error(
        "{literal} is not valid JSON at line {line} column {column} of {path} (JSON numbers must be finite)"
    )]
    NonFiniteLiteral {
        /// The file.
        path: String,
        /// `NaN`, `Infinity` or `-Infinity`, as written.
        literal: &'static str,
        /// 1-based line.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
    },
    /// The file is not a valid detection-results JSON.
    #[error("{path}: not a nuScenes detection-results file: {source}")]
    Json {
        /// The file.
        path: String,
        /// The cause.
        source: serde_json::Error,
    },
}

impl DetectionFile {
    /// The sample token of a frame stamp.
    pub fn token(stamp_ns: i64) -> String {
        stamp_ns.to_string()
    }

    /// Reads a detection-results file.
    pub fn read(path: &Path) -> Result<Self, LabelsError> {
        let text = std::fs::read_to_string(path).map_err(|source| LabelsError::Io {
            path: path.display().to_string(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| {
            let path = path.display().to_string();
            // Name a non-finite literal when serde_json stopped at or after it.
            match find_non_finite_literal(&text) {
                Some((literal, line, column))
                    if (line, column) <= (source.line(), source.column()) =>
                {
                    LabelsError::NonFiniteLiteral {
                        path,
                        literal,
                        line,
                        column,
                    }
                }
                _ => LabelsError::Json { path, source },
            }
        })
    }

    /// Writes the file atomically (temp name, then rename), pretty-printed, keys in sorted order.
    pub fn write(&self, path: &Path) -> Result<(), LabelsError> {
        let io = |source| LabelsError::Io {
            path: path.display().to_string(),
            source,
        };
        let text = serde_json::to_string_pretty(self).map_err(|source| LabelsError::Json {
            path: path.display().to_string(),
            source,
        })?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}

/// Non-finite literals some JSON writers emit, longest first (`-Infinity` before `Infinity`).
const NON_FINITE_LITERALS: [&str; 4] = ["-Infinity", "+Infinity", "Infinity", "NaN"];

/// The first bare `NaN` / `Infinity` / `-Infinity` outside a string, with its 1-based line and
/// column (in characters).
fn find_non_finite_literal(text: &str) -> Option<(&'static str, usize, usize)> {
    let (mut line, mut column) = (1, 0);
    let (mut in_string, mut escaped) = (false, false);
    for (at, c) in text.char_indices() {
        if c == '\n' {
            line += 1;
            column = 0;
            continue;
        }
        column += 1;
        if in_string {
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_string = false,
                _ => {}
            }
            continue;
        }
        if c == '"' {
            in_string = true;
        } else if let Some(lit) = NON_FINITE_LITERALS
            .iter()
            .find(|lit| text[at..].starts_with(**lit))
        {
            return Some((*lit, line, column));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_round_trips_through_quaternion() {
        for yaw in [-3.0_f64, -1.0, 0.0, 0.5, 3.1] {
            let b = DetectionBox {
                sample_token: "1".into(),
                translation: [0.0; 3],
                size: [1.0; 3],
                rotation: DetectionBox::rotation_from_yaw(yaw),
                velocity: [0.0; 2],
                detection_name: VEHICLE.into(),
                detection_score: 0.5,
                attribute_name: String::new(),
                track_id: None,
                num_pts: None,
                category: None,
                heading_source: None,
            };
            assert!((b.yaw() - yaw).abs() < 1e-12);
        }
    }

    fn read_text(name: &str, text: &str) -> Result<DetectionFile, LabelsError> {
        let dir = std::env::temp_dir().join(format!("rsu_labels_{name}_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, text).unwrap();
        let r = DetectionFile::read(&path);
        std::fs::remove_dir_all(&dir).unwrap();
        r
    }

    #[test]
    fn nan_and_infinity_are_named_with_line_column_and_file() {
        for (lit, text) in [
            (
                "NaN",
                "{\"results\": {\"1\": [\n  {\"sample_token\": \"1\", \"translation\": [NaN, 0, 0]}]}}",
            ),
            (
                "-Infinity",
                "{\"results\": {\"1\": [\n  {\"sample_token\": \"1\", \"translation\": [-Infinity, 0, 0]}]}}",
            ),
            (
                "Infinity",
                "{\"results\": {\"1\": [\n  {\"sample_token\": \"1\", \"translation\": [Infinity, 0, 0]}]}}",
            ),
        ] {
            let e = read_text("nonfinite", text).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("{lit} is not valid JSON at line 2 column 41 of "))
                    && msg.contains("nonfinite.json"),
                "{msg}"
            );
        }
    }

    #[test]
    fn nan_inside_a_string_is_not_mistaken_for_a_number() {
        // The error is serde_json's own (a missing field), not a NaN message.
        let text = r#"{"results": {"1": [{"sample_token": "NaN \" Infinity", "translation": [0, 0, 0]}]}}"#;
        let e = read_text("nanstring", text).unwrap_err();
        assert!(matches!(e, LabelsError::Json { .. }), "{e}");
        assert_eq!(find_non_finite_literal(text), None);
        assert_eq!(find_non_finite_literal("[1,\n NaN]"), Some(("NaN", 2, 2)));
    }

    #[test]
    fn reads_file_without_optional_keys_and_writes_them_back_sorted() {
        let text = r#"{"meta":{"use_lidar":true},"results":{"20":[],"10":[{"sample_token":"10",
            "translation":[1,2,3],"size":[2,4.5,1.6],"rotation":[1,0,0,0],"velocity":[0,0],
            "detection_name":"car","detection_score":0.9,"attribute_name":""}]}}"#;
        let f: DetectionFile = serde_json::from_str(text).unwrap();
        assert_eq!(f.results.len(), 2);
        assert_eq!(f.results["10"][0].track_id, None);
        let out = serde_json::to_string(&f).unwrap();
        assert!(out.find("\"10\"").unwrap() < out.find("\"20\"").unwrap());
        assert!(!out.contains("track_id"));
    }
}
