//! nuScenes tracking results (`DIR/nuscenes-tracking/results.json`), the submission format the
//! nuscenes-devkit tracking evaluation reads (`eval/tracking/data_classes.py`, `TrackingBox`):
//!
//! `{"meta": {...}, "results": {sample_token: [{sample_token, translation, size, rotation,
//! velocity, tracking_id, tracking_name, tracking_score}, ...]}}`
//!
//! Boxes come from the labels (`labels.json`): size stays (w, l, h), rotation (w, x, y, z), our
//! `car` is the tracking class `car`. A box without a track id (a method that does not track)
//! cannot be a tracking result and is left out and counted. Every frame keeps its key, with an
//! empty list when it has no box (the evaluation requires every sample).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::write_atomic;
use crate::labels::DetectionFile;

/// The tracking classes of the nuScenes tracking challenge.
pub const TRACKING_NAMES: [&str; 7] = [
    "bicycle",
    "bus",
    "car",
    "motorcycle",
    "pedestrian",
    "trailer",
    "truck",
];

#[derive(Debug, Serialize)]
struct TrackingBox<'a> {
    sample_token: &'a str,
    translation: [f64; 3],
    size: [f64; 3],
    rotation: [f64; 4],
    velocity: [f64; 2],
    tracking_id: &'a str,
    tracking_name: &'a str,
    tracking_score: f64,
}

#[derive(Debug, Serialize)]
struct TrackingFile<'a> {
    meta: BTreeMap<String, serde_json::Value>,
    results: BTreeMap<&'a str, Vec<TrackingBox<'a>>>,
}

/// What a tracking export wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackingSummary {
    /// Frames (sample tokens).
    pub frames: usize,
    /// Boxes written.
    pub boxes: usize,
    /// Boxes left out: no track id, or a class outside [`TRACKING_NAMES`].
    pub skipped: usize,
}

/// Writes `labels` as nuScenes tracking results to `path` (atomically).
pub fn write(labels: &DetectionFile, path: &Path) -> std::io::Result<TrackingSummary> {
    let mut results = BTreeMap::new();
    let (mut boxes, mut skipped) = (0, 0);
    for (token, frame) in &labels.results {
        let mut out = Vec::new();
        for b in frame {
            let name = b.detection_name.as_str();
            match &b.track_id {
                Some(id) if TRACKING_NAMES.contains(&name) => out.push(TrackingBox {
                    sample_token: token,
                    translation: b.translation,
                    size: b.size,
                    rotation: b.rotation,
                    velocity: b.velocity,
                    tracking_id: id,
                    tracking_name: name,
                    tracking_score: b.detection_score.clamp(0.0, 1.0),
                }),
                _ => skipped += 1,
            }
        }
        boxes += out.len();
        results.insert(token.as_str(), out);
    }
    let mut meta = labels.meta.clone();
    meta.insert("use_lidar".into(), serde_json::json!(true));
    meta.insert("use_camera".into(), serde_json::json!(false));
    meta.insert("use_radar".into(), serde_json::json!(false));
    meta.insert("use_map".into(), serde_json::json!(false));
    meta.insert("use_external".into(), serde_json::json!(false));
    let file = TrackingFile { meta, results };
    let text = serde_json::to_string(&file).expect("tracking results serialise");
    write_atomic(path, text.as_bytes())?;
    Ok(TrackingSummary {
        frames: labels.results.len(),
        boxes,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::labels::DetectionBox;

    #[test]
    fn tracked_boxes_become_tracking_results_and_untracked_ones_are_counted() {
        let mut f: DetectionFile = serde_json::from_str(r#"{"meta": {}, "results": {}}"#).unwrap();
        let b = |track: Option<&str>| DetectionBox {
            sample_token: "100".into(),
            translation: [1.0, 2.0, 0.8],
            size: [1.9, 4.5, 1.6],
            rotation: DetectionBox::rotation_from_yaw(0.3),
            velocity: [3.0, 0.0],
            detection_name: "car".into(),
            detection_score: 0.8,
            attribute_name: String::new(),
            track_id: track.map(str::to_owned),
            num_pts: None,
            category: None,
            heading_source: None,
        };
        f.results.insert("100".into(), vec![b(Some("7")), b(None)]);
        f.results.insert("200".into(), Vec::new());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("results.json");
        let s = write(&f, &p).unwrap();
        assert_eq!((s.frames, s.boxes, s.skipped), (2, 1, 1));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let r = &v["results"]["100"][0];
        assert_eq!(r["tracking_id"], "7");
        assert_eq!(r["tracking_name"], "car");
        assert_eq!(r["tracking_score"], 0.8);
        assert_eq!(r["size"], serde_json::json!([1.9, 4.5, 1.6]));
        assert_eq!(
            v["results"]["200"],
            serde_json::json!([]),
            "every sample keeps its key"
        );
        assert_eq!(v["meta"]["use_lidar"], true);
    }
}
