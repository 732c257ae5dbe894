//! ASAM OpenLABEL 1.0 export (`DIR/openlabel/<sequence>.json`): one document per sequence (bag),
//! in the form the OpenLABEL 1.0.0 JSON schema accepts, with TUMTraf's cuboid convention.
//!
//! - `metadata`: `schema_version` 1.0.0, `name` (the sequence), `tagged_file` (the bag),
//!   `annotator` (this exporter, its version and the labeling method), `comment`.
//! - `coordinate_systems`: the site frame (`local_cs`, the root) and each sensor's frame
//!   (`sensor_cs`) with `pose_wrt_parent` (a row-major 4x4 matrix mapping the sensor's points into
//!   the site frame, as TUMTraf's files use it).
//! - `streams`: one `lidar` stream per sensor, named by its frame id, `uri` = its topic.
//! - `objects`: one per track, keyed by a UUID derived from (sequence, track id), stable across
//!   re-runs; `type` `CAR` for the project's merged vehicle class (any wheeled vehicle; other
//!   classes upper-cased), `name` `<type>_<track id>`, `frame_intervals` where it was labeled. A
//!   box without a track id (methods that do not track) is its own object.
//! - `frames`: the sequence's synchronized frames numbered 0.. in stamp order;
//!   `frame_properties.timestamp` in seconds (a number, as TUMTraf) and `sample_token` (our
//!   frame key, integer nanoseconds); `objects.<uuid>.object_data.cuboid` = one `shape3D` cuboid,
//!   `val` `[x, y, z, qx, qy, qz, qw, length, width, height]` (centre, scalar-last quaternion) in
//!   the site frame (`coordinate_system`), with attributes `num.score` (the label's confidence),
//!   `num.num_points` when known, `vec.velocity` `[vx, vy]` (m/s, site frame) and
//!   `text.attribute` (the nuScenes attribute) when set.
//!
//! TUMTraf's own tools read a dialect the schema rejects (a cuboid object instead of an array,
//! `name`/`type` per frame); [`crate::openlabel`] reads both, this writer writes the schema's.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;

use super::{fnv1a, write_atomic};
use crate::labels::{DetectionFile, VEHICLE};
use crate::openlabel::{
    Attributes, CoordinateSystem, Cuboid, Document, Frame, FrameInterval, FrameObject,
    FrameProperties, Metadata, Named, Object, ObjectData, OpenLabel, SCHEMA_VERSION, Stream,
    TransformData,
};

/// A sensor of the sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInfo {
    /// Its frame id (the coordinate system's and the stream's name).
    pub frame_id: String,
    /// Its topic.
    pub topic: String,
    /// Maps its points into the site frame.
    pub site_from_sensor: Isometry3<f64>,
}

/// What goes into the document besides the labels.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceInfo<'a> {
    /// The sequence name.
    pub sequence: &'a str,
    /// The bag.
    pub bag: &'a str,
    /// The site (fixed) frame.
    pub site_frame: &'a str,
    /// The labeling method.
    pub method: &'a str,
    /// The sensors.
    pub sensors: &'a [SensorInfo],
}

/// The OpenLABEL type of a detection name.
pub fn object_type(detection_name: &str) -> String {
    if detection_name == VEHICLE {
        "CAR".into()
    } else {
        detection_name.to_ascii_uppercase().replace(' ', "_")
    }
}

/// A UUID-shaped key from a hash of `parts` (version 8, "custom", RFC 9562; stable per input).
pub fn uuid_of(parts: &[&str]) -> String {
    let text = parts.join("\u{1f}");
    let hi = fnv1a(0x5253_555f_6f6c_6831, &text);
    let lo = fnv1a(0x5253_555f_6f6c_6832, &text);
    let mut b = [0_u8; 16];
    b[..8].copy_from_slice(&hi.to_be_bytes());
    b[8..].copy_from_slice(&lo.to_be_bytes());
    b[6] = (b[6] & 0x0f) | 0x80; // version 8
    b[8] = (b[8] & 0x3f) | 0x80; // RFC variant
    let h: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

/// The document of one sequence: every frame of `labels` (numbered in stamp order).
pub fn document(info: &SequenceInfo, labels: &DetectionFile) -> Document {
    let mut coordinate_systems = BTreeMap::new();
    coordinate_systems.insert(
        info.site_frame.to_string(),
        CoordinateSystem {
            kind: "local_cs".into(),
            parent: String::new(),
            children: info.sensors.iter().map(|s| s.frame_id.clone()).collect(),
            pose_wrt_parent: None,
        },
    );
    let mut streams = BTreeMap::new();
    for s in info.sensors {
        coordinate_systems.insert(
            s.frame_id.clone(),
            CoordinateSystem {
                kind: "sensor_cs".into(),
                parent: info.site_frame.to_string(),
                children: Vec::new(),
                pose_wrt_parent: Some(TransformData::from_isometry(&s.site_from_sensor)),
            },
        );
        streams.insert(
            s.frame_id.clone(),
            Stream {
                kind: "lidar".into(),
                description: Some("roadside LiDAR".into()),
                uri: Some(s.topic.clone()),
                stream_properties: None,
            },
        );
    }
    let mut stamps: Vec<(i64, &String)> = labels
        .results
        .keys()
        .filter_map(|k| Some((k.parse::<i64>().ok()?, k)))
        .collect();
    stamps.sort();
    let mut objects: BTreeMap<String, Object> = BTreeMap::new();
    let mut frames = BTreeMap::new();
    for (n, (stamp, key)) in stamps.iter().enumerate() {
        let n = n as u64;
        let mut frame = Frame {
            objects: BTreeMap::new(),
            frame_properties: Some(FrameProperties {
                timestamp: Some(serde_json::json!(*stamp as f64 * 1e-9)),
                extra: [("sample_token".to_string(), serde_json::json!(key))]
                    .into_iter()
                    .collect(),
            }),
        };
        for (k, b) in labels.results[*key].iter().enumerate() {
            let kind = object_type(&b.detection_name);
            let (uid, name) = match &b.track_id {
                Some(t) => (uuid_of(&[info.sequence, t]), format!("{kind}_{t}")),
                None => (
                    uuid_of(&[info.sequence, key, &k.to_string()]),
                    format!("{kind}_{key}_{k}"),
                ),
            };
            let pose = Isometry3::new(
                nalgebra::Vector3::from(b.translation),
                nalgebra::Vector3::z() * b.yaw(),
            );
            let [w, l, h] = b.size;
            let mut cuboid = Cuboid::from_pose("shape3D", &pose, [l, w, h]);
            cuboid.coordinate_system = Some(info.site_frame.to_string());
            let mut attributes = Attributes {
                num: vec![Named::new("score", b.detection_score)],
                vec: vec![Named::new(
                    "velocity",
                    b.velocity.iter().map(|v| serde_json::json!(v)).collect(),
                )],
                ..Attributes::default()
            };
            if let Some(p) = b.num_pts {
                attributes.num.push(Named::new("num_points", f64::from(p)));
            }
            if !b.attribute_name.is_empty() {
                attributes
                    .text
                    .push(Named::new("attribute", b.attribute_name.clone()));
            }
            cuboid.attributes = attributes;
            let object = objects.entry(uid.clone()).or_insert_with(|| Object {
                name,
                kind,
                frame_intervals: Vec::new(),
            });
            match object.frame_intervals.last_mut() {
                Some(iv) if iv.frame_end + 1 == n => iv.frame_end = n,
                Some(iv) if iv.frame_end == n => {}
                _ => object.frame_intervals.push(FrameInterval {
                    frame_start: n,
                    frame_end: n,
                }),
            }
            frame.objects.insert(
                uid,
                FrameObject {
                    object_data: ObjectData {
                        cuboid: vec![cuboid],
                        ..ObjectData::default()
                    },
                },
            );
        }
        frames.insert(n, frame);
    }
    let mut metadata = serde_json::Map::new();
    metadata.insert("name".into(), info.sequence.into());
    metadata.insert("tagged_file".into(), info.bag.into());
    metadata.insert(
        "annotator".into(),
        format!(
            "rsu-autolabel {} ({})",
            env!("CARGO_PKG_VERSION"),
            info.method
        )
        .into(),
    );
    metadata.insert(
        "comment".into(),
        "automatic labels of vehicles in roadside LiDAR; cuboids in the site frame".into(),
    );
    let frame_intervals = if stamps.is_empty() {
        Vec::new()
    } else {
        vec![FrameInterval {
            frame_start: 0,
            frame_end: stamps.len() as u64 - 1,
        }]
    };
    Document {
        openlabel: OpenLabel {
            metadata: Metadata {
                schema_version: SCHEMA_VERSION.into(),
                extra: metadata,
            },
            coordinate_systems,
            streams,
            objects,
            frames,
            frame_intervals,
        },
    }
}

/// Writes the sequence's document into `dir` as `<sequence>.json` (atomically; a re-run of the
/// same bag replaces it; another bag of the same name gets the name with a hash of its path).
/// Returns the file written.
pub fn write(
    dir: &Path,
    info: &SequenceInfo,
    labels: &DetectionFile,
) -> std::io::Result<std::path::PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut path = dir.join(format!("{}.json", info.sequence));
    let other_bag = std::fs::read(&path)
        .ok()
        .and_then(|b| Document::from_slice(&b).ok())
        .and_then(|d| {
            d.openlabel
                .metadata
                .extra
                .get("tagged_file")
                .and_then(|v| v.as_str().map(str::to_owned))
        })
        .is_some_and(|b| b != info.bag);
    let mut info = info.clone();
    let renamed;
    if other_bag {
        renamed = format!("{}-{:08x}", info.sequence, fnv1a(0, info.bag) as u32);
        info.sequence = &renamed;
        path = dir.join(format!("{renamed}.json"));
    }
    write_atomic(&path, &document(&info, labels).to_json())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::labels::DetectionBox;

    fn labels() -> DetectionFile {
        let mut f = DetectionFile::default();
        for (stamp, tracks) in [
            (200_i64, vec!["7"]),
            (100, vec!["7", "9"]),
            (300, vec![]),
            (400, vec!["7"]),
        ] {
            let token = DetectionFile::token(stamp);
            let boxes = tracks
                .iter()
                .map(|t| DetectionBox {
                    sample_token: token.clone(),
                    translation: [10.0, -2.0, 0.8],
                    size: [1.9, 4.5, 1.6],
                    rotation: DetectionBox::rotation_from_yaw(0.5),
                    velocity: [1.0, 2.0],
                    detection_name: VEHICLE.into(),
                    detection_score: 0.9,
                    attribute_name: "vehicle.moving".into(),
                    track_id: Some((*t).into()),
                    num_pts: Some(42),
                    category: None,
                    heading_source: None,
                })
                .collect();
            f.results.insert(token, boxes);
        }
        f
    }

    fn info(sensors: &[SensorInfo]) -> SequenceInfo<'_> {
        SequenceInfo {
            sequence: "seq",
            bag: "/bags/seq",
            site_frame: "site",
            method: "refined",
            sensors,
        }
    }

    #[test]
    fn tracks_are_objects_with_frame_intervals_and_cuboids_read_back() {
        let sensors = [SensorInfo {
            frame_id: "lidar_a".into(),
            topic: "/rsu/lidar_a/points".into(),
            site_from_sensor: Isometry3::translation(1.0, 2.0, 7.0),
        }];
        let doc = document(&info(&sensors), &labels());
        let ol = &doc.openlabel;
        assert_eq!(ol.frames.len(), 4);
        assert_eq!(ol.objects.len(), 2);
        let car7 = &ol.objects[&uuid_of(&["seq", "7"])];
        assert_eq!((car7.kind.as_str(), car7.name.as_str()), ("CAR", "CAR_7"));
        // Frames 0, 1 (stamps 100, 200), not 2 (300, empty), 3 (400).
        let iv: Vec<(u64, u64)> = car7
            .frame_intervals
            .iter()
            .map(|i| (i.frame_start, i.frame_end))
            .collect();
        assert_eq!(iv, vec![(0, 1), (3, 3)]);
        let f0 = &ol.frames[&0];
        let props = f0.frame_properties.as_ref().unwrap();
        assert_eq!(props.extra["sample_token"], "100");
        let c = &f0.objects[&uuid_of(&["seq", "7"])].object_data.cuboid[0];
        let p = c.pose().unwrap();
        assert_eq!(p.size, [4.5, 1.9, 1.6]);
        assert!((p.pose.rotation.euler_angles().2 - 0.5).abs() < 1e-12);
        assert_eq!(c.attributes.num("score"), Some(0.9));
        assert_eq!(c.attributes.num("num_points"), Some(42.0));
        // Through JSON and the reader: the sensor pose is the one given.
        let back = Document::from_slice(&doc.to_json()).unwrap();
        assert_eq!(back.openlabel.objects, doc.openlabel.objects);
        assert_eq!(
            back.openlabel.coordinate_systems,
            doc.openlabel.coordinate_systems
        );
        let cb = &back.openlabel.frames[&0].objects[&uuid_of(&["seq", "7"])]
            .object_data
            .cuboid[0];
        for (a, b) in cb.val.iter().zip(&c.val) {
            assert!((a - b).abs() < 1e-12); // serde_json parses to within an ulp
        }
        let pose = back.pose_in("site", "lidar_a").unwrap().unwrap();
        assert!((pose.translation.vector - nalgebra::Vector3::new(1.0, 2.0, 7.0)).norm() < 1e-12);
    }

    #[test]
    fn uuids_are_stable_well_formed_and_distinct() {
        let a = uuid_of(&["seq", "7"]);
        assert_eq!(a, uuid_of(&["seq", "7"]));
        assert_ne!(a, uuid_of(&["seq", "8"]));
        assert_ne!(uuid_of(&["a", "bc"]), uuid_of(&["ab", "c"]));
        assert_eq!(a.len(), 36);
        assert_eq!(&a[14..15], "8");
        assert!(matches!(&a[19..20], "8" | "9" | "a" | "b"), "{a}");
    }

    #[test]
    fn a_rerun_replaces_and_another_bag_of_the_same_name_is_kept_beside() {
        let dir = tempfile::tempdir().unwrap();
        let p1 = write(dir.path(), &info(&[]), &labels()).unwrap();
        let p2 = write(dir.path(), &info(&[]), &labels()).unwrap();
        assert_eq!(p1, p2);
        let other = SequenceInfo {
            bag: "/other/seq",
            ..info(&[])
        };
        let p3 = write(dir.path(), &other, &labels()).unwrap();
        assert_ne!(p3, p1);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }
}
