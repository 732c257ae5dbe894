//! ASAM OpenLABEL 1.0 documents: the subset 3D LiDAR labels use (coordinate systems, streams,
//! objects with frame intervals, frames with cuboids and their attributes).
//!
//! Reading is lenient, writing is strict:
//! - read: both the schema's form and the TUMTraf dialect the TUMTraf dataset ships (a cuboid given
//!   as one object rather than an array, `name` and `type` inside the per-frame `object_data`,
//!   extra keys such as `bbox: []` kept in [`ObjectData::extra`]);
//! - write ([`Document::to_json`]): what the OpenLABEL 1.0.0 JSON schema accepts: `cuboid` an array,
//!   `name` and `type` only in the top-level `objects` (with their `frame_intervals`), per-frame
//!   objects holding `object_data` alone.
//!
//! Cuboid `val` (the schema's two forms): 10 numbers `x, y, z, qx, qy, qz, qw, sx, sy, sz` (centre,
//! scalar-last quaternion, size along the box's own x, y, z: length, width, height), or 9 numbers
//! `x, y, z, rx, ry, rz, sx, sy, sz` with Euler angles applied as `Rz(rz) * Ry(ry) * Rx(rx)`.
//! The cuboid is in the coordinate system its `coordinate_system` names, else in the one the file's
//! context gives (for TUMTraf: the LiDAR of the `sensor_id` attribute).
//!
//! Coordinate systems: `pose_wrt_parent` maps the child's points into the parent
//! (`X_parent = pose * X_child`). Warning for TUMTraf files: the `frame_properties.transforms`
//! matrices named `<lidar>_to_s110_base` are the inverses of that (they map base points into the
//! LiDAR); this module never reads them.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};

/// The only schema version this module reads and writes.
pub const SCHEMA_VERSION: &str = "1.0.0";

/// A whole OpenLABEL file: `{"openlabel": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Document {
    /// The root object.
    pub openlabel: OpenLabel,
}

/// The `openlabel` object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OpenLabel {
    /// `metadata` (`schema_version` is required).
    pub metadata: Metadata,
    /// Coordinate systems by name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub coordinate_systems: BTreeMap<String, CoordinateSystem>,
    /// Streams (sensors) by name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub streams: BTreeMap<String, Stream>,
    /// Objects by uid (a UUID or an integer), with their static name, type and frame intervals.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub objects: BTreeMap<String, Object>,
    /// Frames by frame number.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub frames: BTreeMap<u64, Frame>,
    /// Frame intervals the document covers.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub frame_intervals: Vec<FrameInterval>,
}

/// `metadata`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Must be "1.0.0".
    pub schema_version: String,
    /// Every other key (annotator, comment, name, tagged_file, ...).
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A coordinate system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoordinateSystem {
    /// `scene_cs`, `local_cs`, `sensor_cs`, ...
    #[serde(rename = "type")]
    pub kind: String,
    /// The parent's name ("" for a root).
    pub parent: String,
    /// Children's names.
    #[serde(default)]
    pub children: Vec<String>,
    /// The pose of this system in its parent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_wrt_parent: Option<TransformData>,
}

/// A transform: a row-major 4x4 matrix, or a scalar-last quaternion with a translation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformData {
    /// 16 numbers, row-major.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix4x4: Option<Vec<f64>>,
    /// `x, y, z, w`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quaternion: Option<Vec<f64>>,
    /// `x, y, z`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<Vec<f64>>,
}

impl TransformData {
    /// A transform as a row-major 4x4 matrix.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let m = iso.to_homogeneous();
        let mut v = Vec::with_capacity(16);
        for r in 0..4 {
            for c in 0..4 {
                v.push(m[(r, c)]);
            }
        }
        Self {
            matrix4x4: Some(v),
            quaternion: None,
            translation: None,
        }
    }

    /// The rigid transform, or why it is not one.
    pub fn isometry(&self) -> Result<Isometry3<f64>, OpenLabelError> {
        if let Some(m) = &self.matrix4x4 {
            return isometry_from_matrix(m);
        }
        match (&self.quaternion, &self.translation) {
            (Some(q), Some(t)) if q.len() == 4 && t.len() == 3 => {
                let q = unit_quaternion_xyzw([q[0], q[1], q[2], q[3]])?;
                Ok(Isometry3::from_parts(
                    Translation3::new(t[0], t[1], t[2]),
                    q,
                ))
            }
            _ => Err(OpenLabelError::Transform(
                "neither matrix4x4 (16 numbers) nor quaternion (4) + translation (3)".into(),
            )),
        }
    }
}

/// A row-major 4x4 rigid transform (rotation orthonormal within 1e-3, last row 0 0 0 1).
pub fn isometry_from_matrix(m: &[f64]) -> Result<Isometry3<f64>, OpenLabelError> {
    if m.len() != 16 || m.iter().any(|v| !v.is_finite()) {
        return Err(OpenLabelError::Transform(format!(
            "a 4x4 matrix needs 16 finite numbers, got {}",
            m.len()
        )));
    }
    let mat = Matrix4::from_row_slice(m);
    let last = [mat[(3, 0)], mat[(3, 1)], mat[(3, 2)], mat[(3, 3)]];
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
        return Err(OpenLabelError::Transform(format!(
            "the last row of a rigid 4x4 matrix is 0 0 0 1, got {last:?}"
        )));
    }
    let r: Matrix3<f64> = mat.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-3 || r.determinant() < 0.0 {
        return Err(OpenLabelError::Transform(format!(
            "the rotation part is not a rotation (|R^T R - I| = {err:.2e}, det {:.3})",
            r.determinant()
        )));
    }
    // Re-orthonormalise (calibration files carry 8 digits).
    let rot = Rotation3::from_matrix(&r);
    Ok(Isometry3::from_parts(
        Translation3::new(mat[(0, 3)], mat[(1, 3)], mat[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

fn unit_quaternion_xyzw(q: [f64; 4]) -> Result<UnitQuaternion<f64>, OpenLabelError> {
    let [x, y, z, w] = q;
    let n = (x * x + y * y + z * z + w * w).sqrt();
    if !n.is_finite() || n < 1e-6 {
        return Err(OpenLabelError::Transform(format!(
            "quaternion {q:?} has no direction"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        w, x, y, z,
    )))
}

/// A stream (sensor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stream {
    /// camera, lidar, radar, gps_imu, other.
    #[serde(rename = "type")]
    pub kind: String,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Where the data is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uri: Option<String>,
    /// Intrinsics and the like, as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream_properties: Option<Value>,
}

/// A top-level object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Name.
    pub name: String,
    /// Class.
    #[serde(rename = "type")]
    pub kind: String,
    /// Frames in which the object exists.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub frame_intervals: Vec<FrameInterval>,
}

/// An inclusive interval of frame numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameInterval {
    /// First frame.
    pub frame_start: u64,
    /// Last frame (inclusive).
    pub frame_end: u64,
}

/// One frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Objects in this frame by uid.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub objects: BTreeMap<String, FrameObject>,
    /// Timestamp, file names, ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_properties: Option<FrameProperties>,
}

/// `frame_properties`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameProperties {
    /// Seconds (a number) or any string.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp: Option<Value>,
    /// Every other key (streams, point_cloud_file_name, transforms, ...).
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// One object in one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameObject {
    /// Its data in this frame.
    pub object_data: ObjectData,
}

/// `object_data`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectData {
    /// TUMTraf dialect only (the schema keeps the name in the top-level object).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// TUMTraf dialect only (the schema keeps the type in the top-level object).
    #[serde(default, rename = "type", skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// Cuboids (the schema's array; a single object is read as one).
    #[serde(
        default,
        deserialize_with = "one_or_many",
        skip_serializing_if = "Vec::is_empty"
    )]
    pub cuboid: Vec<Cuboid>,
    /// Every other key, as given (`bbox`, `poly3d`, ...).
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

fn one_or_many<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Cuboid>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(Box<Cuboid>),
        Many(Vec<Cuboid>),
    }
    Ok(match OneOrMany::deserialize(d)? {
        OneOrMany::One(c) => vec![*c],
        OneOrMany::Many(v) => v,
    })
}

/// A cuboid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cuboid {
    /// Name of this geometry (e.g. `shape3D`).
    pub name: String,
    /// 10 (quaternion) or 9 (Euler) numbers, see the module docs.
    pub val: Vec<f64>,
    /// The coordinate system of `val`, when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coordinate_system: Option<String>,
    /// Attributes.
    #[serde(default, skip_serializing_if = "Attributes::is_empty")]
    pub attributes: Attributes,
}

/// A cuboid's pose and size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CuboidPose {
    /// Centre and orientation.
    pub pose: Isometry3<f64>,
    /// Size along the box's x, y, z (length, width, height), metres.
    pub size: [f64; 3],
}

impl Cuboid {
    /// The cuboid's pose and size, or why `val` does not hold one.
    pub fn pose(&self) -> Result<CuboidPose, OpenLabelError> {
        let v = &self.val;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(OpenLabelError::Cuboid(format!(
                "{}: non-finite value in {v:?}",
                self.name
            )));
        }
        let (rot, size) = match v.len() {
            10 => (
                unit_quaternion_xyzw([v[3], v[4], v[5], v[6]])?,
                [v[7], v[8], v[9]],
            ),
            9 => (
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v[5])
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), v[4])
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), v[3]),
                [v[6], v[7], v[8]],
            ),
            n => {
                return Err(OpenLabelError::Cuboid(format!(
                    "{}: val has {n} numbers, 9 or 10 expected",
                    self.name
                )));
            }
        };
        if size.iter().any(|s| *s <= 0.0) {
            return Err(OpenLabelError::Cuboid(format!(
                "{}: size {size:?} is not positive",
                self.name
            )));
        }
        Ok(CuboidPose {
            pose: Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), rot),
            size,
        })
    }

    /// A 10-number cuboid from a pose and a size (length, width, height).
    pub fn from_pose(name: &str, pose: &Isometry3<f64>, size: [f64; 3]) -> Self {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        Self {
            name: name.to_string(),
            val: vec![t.x, t.y, t.z, q.i, q.j, q.k, q.w, size[0], size[1], size[2]],
            coordinate_system: None,
            attributes: Attributes::default(),
        }
    }
}

/// Typed attribute lists.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Attributes {
    /// Text attributes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub text: Vec<Named<String>>,
    /// Number attributes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub num: Vec<Named<f64>>,
    /// Vector attributes (numbers or strings).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub vec: Vec<Named<Vec<Value>>>,
    /// Boolean attributes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub boolean: Vec<Named<bool>>,
}

impl Attributes {
    /// No attribute at all.
    pub fn is_empty(&self) -> bool {
        self.text.is_empty()
            && self.num.is_empty()
            && self.vec.is_empty()
            && self.boolean.is_empty()
    }

    /// The first text attribute called `name`.
    pub fn text(&self, name: &str) -> Option<&str> {
        self.text
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.val.as_str())
    }

    /// The first number attribute called `name`.
    pub fn num(&self, name: &str) -> Option<f64> {
        self.num.iter().find(|a| a.name == name).map(|a| a.val)
    }
}

/// `{"name": ..., "val": ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Named<T> {
    /// Attribute name.
    pub name: String,
    /// Its value.
    pub val: T,
}

impl<T> Named<T> {
    /// An attribute.
    pub fn new(name: &str, val: T) -> Self {
        Self {
            name: name.to_string(),
            val,
        }
    }
}

/// A document that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum OpenLabelError {
    /// Not JSON, or not OpenLABEL's shape.
    #[error("not an OpenLABEL document: {0}")]
    Json(#[from] serde_json::Error),
    /// A schema version this module does not read.
    #[error("OpenLABEL schema_version {0:?}, only {SCHEMA_VERSION:?} is read")]
    Version(String),
    /// A transform that is not rigid.
    #[error("bad transform: {0}")]
    Transform(String),
    /// A cuboid without a usable pose.
    #[error("bad cuboid {0}")]
    Cuboid(String),
}

impl Document {
    /// Parses a document (either form, see the module docs); the schema version must be 1.0.0.
    pub fn from_slice(bytes: &[u8]) -> Result<Self, OpenLabelError> {
        let doc: Document = serde_json::from_slice(bytes)?;
        if doc.openlabel.metadata.schema_version != SCHEMA_VERSION {
            return Err(OpenLabelError::Version(
                doc.openlabel.metadata.schema_version,
            ));
        }
        Ok(doc)
    }

    /// The document as JSON bytes.
    pub fn to_json(&self) -> Vec<u8> {
        // Serialising plain data with string keys cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// An object's class in frame `frame`: the frame's own `type` (TUMTraf dialect) or the
    /// top-level object's.
    pub fn object_type<'a>(&'a self, uid: &str, data: &'a ObjectData) -> Option<&'a str> {
        data.kind
            .as_deref()
            .or_else(|| self.openlabel.objects.get(uid).map(|o| o.kind.as_str()))
    }

    /// The pose of coordinate system `child` in its ancestor `ancestor` (composing
    /// `pose_wrt_parent` up the tree); `None` when `ancestor` is not above `child` or a pose on
    /// the way is missing.
    pub fn pose_in(
        &self,
        ancestor: &str,
        child: &str,
    ) -> Option<Result<Isometry3<f64>, OpenLabelError>> {
        let cs = &self.openlabel.coordinate_systems;
        let mut pose = Isometry3::identity();
        let mut at = child;
        for _ in 0..=cs.len() {
            if at == ancestor {
                return Some(Ok(pose));
            }
            let c = cs.get(at)?;
            let p = match c.pose_wrt_parent.as_ref()?.isometry() {
                Ok(p) => p,
                Err(e) => return Some(Err(e)),
            };
            pose = p * pose;
            at = &c.parent;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TUMTRAF_LIKE: &str = r#"{"openlabel": {
      "metadata": {"schema_version": "1.0.0"},
      "coordinate_systems": {
        "base": {"type": "local_cs", "parent": "", "children": ["lidar"]},
        "lidar": {"type": "sensor_cs", "parent": "base", "children": [],
          "pose_wrt_parent": {"matrix4x4": [0,-1,0,1, 1,0,0,2, 0,0,1,7, 0,0,0,1]}}
      },
      "frames": {"10": {"objects": {}}, "2": {"objects": {
        "190cef70-29db-4c16-a73a-827b2d05b82e": {"object_data": {
          "name": "CAR_190cef70", "type": "CAR", "bbox": [],
          "cuboid": {"name": "shape3D", "val": [1, 2, -6, 0, 0, 0.7071068, 0.7071068, 4.5, 1.8, 1.5],
            "attributes": {"num": [{"name": "num_points", "val": 134}],
                           "text": [{"name": "sensor_id", "val": "lidar"}]}}}}},
        "frame_properties": {"timestamp": 1646667310.0532396, "point_cloud_file_name": "a.pcd"}}}
    }}"#;

    #[test]
    fn reads_the_tumtraf_dialect_and_keeps_frame_order_numeric() {
        let doc = Document::from_slice(TUMTRAF_LIKE.as_bytes()).unwrap();
        let frames: Vec<u64> = doc.openlabel.frames.keys().copied().collect();
        assert_eq!(frames, vec![2, 10]);
        let (uid, obj) = doc.openlabel.frames[&2].objects.iter().next().unwrap();
        assert_eq!(doc.object_type(uid, &obj.object_data), Some("CAR"));
        let c = &obj.object_data.cuboid[0];
        assert_eq!(c.attributes.num("num_points"), Some(134.0));
        assert_eq!(c.attributes.text("sensor_id"), Some("lidar"));
        assert_eq!(obj.object_data.extra["bbox"], Value::Array(vec![]));
        let p = c.pose().unwrap();
        assert_eq!(p.size, [4.5, 1.8, 1.5]);
        let yaw = p.pose.rotation.euler_angles().2;
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{yaw}");
    }

    #[test]
    fn poses_compose_child_into_parent() {
        let doc = Document::from_slice(TUMTRAF_LIKE.as_bytes()).unwrap();
        let pose = doc.pose_in("base", "lidar").unwrap().unwrap();
        // A point 1 m along the LiDAR's x lies along the base's +y (rotation of +90 degrees).
        let p = pose * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!(
            (p - nalgebra::Point3::new(1.0, 3.0, 7.0)).norm() < 1e-9,
            "{p}"
        );
        assert!(doc.pose_in("lidar", "base").is_none());
        assert!(doc.pose_in("base", "base").unwrap().is_ok());
    }

    #[test]
    fn writes_the_strict_form_and_reads_it_back() {
        let mut doc = Document::from_slice(TUMTRAF_LIKE.as_bytes()).unwrap();
        for f in doc.openlabel.frames.values_mut() {
            for o in f.objects.values_mut() {
                o.object_data.name = None;
                o.object_data.kind = None;
                o.object_data.extra.clear();
            }
        }
        let json = String::from_utf8(doc.to_json()).unwrap();
        assert!(json.contains(r#""cuboid":[{"name":"shape3D""#), "{json}");
        assert!(!json.contains("CAR_190cef70"), "{json}");
        assert_eq!(Document::from_slice(json.as_bytes()).unwrap(), doc);
    }

    #[test]
    fn bad_input_names_what_is_wrong() {
        let v = TUMTRAF_LIKE.replace("\"1.0.0\"", "\"0.9\"");
        assert!(
            Document::from_slice(v.as_bytes())
                .unwrap_err()
                .to_string()
                .contains("0.9")
        );
        let m = isometry_from_matrix(&[
            2.0, 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
        ]);
        assert!(m.unwrap_err().to_string().contains("not a rotation"));
        let c = Cuboid {
            name: "x".into(),
            val: vec![0.0; 8],
            coordinate_system: None,
            attributes: Attributes::default(),
        };
        assert!(c.pose().unwrap_err().to_string().contains("8 numbers"));
        let round = Cuboid::from_pose(
            "shape3D",
            &Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 0.3)),
            [4.0, 2.0, 1.5],
        );
        let p = round.pose().unwrap();
        assert!((p.pose.rotation.euler_angles().2 - 0.3).abs() < 1e-12);
    }
}
