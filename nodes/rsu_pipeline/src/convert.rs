//! The messages between the cores, both ways: perception's discovered objects <-> rsu_msgs'
//! `DiscoveredObjectArray`, tracker outputs and refined boxes -> `TrackedObjectArray`, and either
//! message -> nuScenes detection boxes.
//!
//! The conversions from a message are exact inverses of the conversions to it on everything the
//! next core reads (the box's f64 centre, size and yaw, the f64 score, counts, per-point positions
//! and capture times): a core fed through the message computes what it computes on the structs.

use rsu_msgs::builtin_interfaces::Time;
use rsu_msgs::geometry_msgs::{Point, Pose, Quaternion, Vector3};
use rsu_msgs::rsu::{
    DiscoveredObject as ObjectMsg, DiscoveredObjectArray, PointSource as PointSourceMsg,
    TrackedObject, TrackedObjectArray,
};
use rsu_msgs::sensor_msgs::{PointCloud2, PointField};
use rsu_msgs::std_msgs::Header;
use rsu_msgs::vision_msgs::BoundingBox3D;
use rsu_perception::boxfit::FittedBox;
use rsu_perception::discovery::DiscoveredObject;
use rsu_perception::labels::{DetectionBox, DetectionFile, VEHICLE};
use rsu_perception::refine::{MotionState, RefinedBox};
use rsu_perception::track::TrackOutput;

/// Bytes per object point: x, y, z as float32.
const XYZ_STEP: u32 = 12;
/// Bytes per object point with its capture time: x, y, z, t as float32.
const XYZT_STEP: u32 = 16;

/// A message that does not hold what a core reads.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MessageError {
    /// An object's point cloud is not the x, y, z[, t] float32 little-endian layout discovery writes.
    #[error("object {object}: point cloud layout is not x,y,z[,t] float32 little endian: {reason}")]
    PointLayout {
        /// The object's id in its array.
        object: u32,
        /// What is wrong.
        reason: String,
    },
    /// A value that must be finite is not.
    #[error("object {object}: `{field}` is not finite ({value})")]
    NonFinite {
        /// The object's id in its array.
        object: u32,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// One frame of discovered objects as perception holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectFrame {
    /// The synchronized frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The objects, in discovery's order (their index is the message's `id`).
    pub objects: Vec<DiscoveredObject>,
}

fn xyz_fields(with_time: bool) -> Vec<PointField> {
    let names: &[&str] = if with_time {
        &["x", "y", "z", "t"]
    } else {
        &["x", "y", "z"]
    };
    names
        .iter()
        .zip((0_u32..).step_by(4))
        .map(|(name, offset)| PointField {
            name: (*name).to_owned(),
            offset,
            datatype: PointField::FLOAT32,
            count: 1,
        })
        .collect()
}

/// The points of an object as a PointCloud2 (height 1, dense, little endian): x, y, z and, when
/// `time_s` is not empty, t.
fn object_cloud(header: &Header, xyz: &[[f32; 3]], time_s: &[f32]) -> PointCloud2 {
    let with_time = !time_s.is_empty();
    let point_step = if with_time { XYZT_STEP } else { XYZ_STEP };
    let mut data = Vec::with_capacity(xyz.len() * point_step as usize);
    for (i, p) in xyz.iter().enumerate() {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        if with_time {
            let t = time_s.get(i).copied().unwrap_or(0.0);
            data.extend_from_slice(&t.to_le_bytes());
        }
    }
    let width = u32::try_from(xyz.len()).unwrap_or(u32::MAX);
    PointCloud2 {
        header: header.clone(),
        height: 1,
        width,
        fields: xyz_fields(with_time),
        is_bigendian: false,
        point_step,
        row_step: width.saturating_mul(point_step),
        data,
        is_dense: true,
    }
}

/// The points and capture times of an object's cloud, checking it is the layout of
/// [`object_cloud`].
fn points_of(id: u32, cloud: &PointCloud2) -> Result<(Vec<[f32; 3]>, Vec<f32>), MessageError> {
    let bad = |reason: String| MessageError::PointLayout { object: id, reason };
    let with_time = match cloud.fields.len() {
        3 => false,
        4 => true,
        n => return Err(bad(format!("{n} fields"))),
    };
    if cloud.fields != xyz_fields(with_time) {
        return Err(bad(
            "fields differ from x,y,z[,t] float32 at offsets 0,4,8[,12]".into(),
        ));
    }
    if cloud.is_bigendian {
        return Err(bad("big endian".into()));
    }
    let step = if with_time { XYZT_STEP } else { XYZ_STEP };
    if cloud.point_step != step {
        return Err(bad(format!(
            "point_step {} (expected {step})",
            cloud.point_step
        )));
    }
    let n = u64::from(cloud.width) * u64::from(cloud.height);
    if n * u64::from(step) != cloud.data.len() as u64 {
        return Err(bad(format!(
            "{} data bytes for {} x {} points of {step} bytes",
            cloud.data.len(),
            cloud.height,
            cloud.width
        )));
    }
    let f32_at = |chunk: &[u8], k: usize| {
        let mut b = [0_u8; 4];
        b.copy_from_slice(&chunk[4 * k..4 * k + 4]);
        f32::from_le_bytes(b)
    };
    let mut xyz = Vec::with_capacity(n as usize);
    let mut time_s = Vec::with_capacity(if with_time { n as usize } else { 0 });
    for chunk in cloud.data.chunks_exact(step as usize) {
        xyz.push([f32_at(chunk, 0), f32_at(chunk, 1), f32_at(chunk, 2)]);
        if with_time {
            time_s.push(f32_at(chunk, 3));
        }
    }
    Ok((xyz, time_s))
}

/// A message header for a frame in the site frame.
pub fn header(stamp_ns: i64, site_frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: site_frame.to_owned(),
    }
}

fn bbox(centre: [f64; 3], lwh: [f64; 3], yaw: f64) -> BoundingBox3D {
    BoundingBox3D {
        center: Pose {
            position: Point {
                x: centre[0],
                y: centre[1],
                z: centre[2],
            },
            orientation: Quaternion::from_yaw(yaw),
        },
        size: Vector3 {
            x: lwh[0],
            y: lwh[1],
            z: lwh[2],
        },
    }
}

/// The message of one frame's discovered objects; `sensor_names[i]` names sensor index `i` (its
/// frame id) in `source_sensors`.
pub fn to_discovered_msg(
    frame: &ObjectFrame,
    site_frame: &str,
    sensor_names: &[String],
) -> DiscoveredObjectArray {
    let header = header(frame.stamp_ns, site_frame);
    let objects = frame
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let f = &o.fitted;
            let mut source_sensors: Vec<String> = o
                .sources
                .iter()
                .map(|&(_, s, _)| {
                    sensor_names
                        .get(usize::from(s))
                        .cloned()
                        .unwrap_or_else(|| format!("sensor_{s}"))
                })
                .collect();
            source_sensors.sort();
            source_sensors.dedup();
            ObjectMsg {
                id: u32::try_from(i).unwrap_or(u32::MAX),
                bbox: bbox(f.centre, [f.length_m, f.width_m, f.height_m], f.yaw),
                score: o.score,
                source_sensors,
                num_points: o.num_points,
                num_frames: o.num_frames,
                points: object_cloud(&header, &o.points, &o.point_time_s),
                yaw: f.yaw,
                fit_cost: f.criterion_value,
                num_sensors: o.num_sensors,
                sources: o
                    .sources
                    .iter()
                    .map(|&(frame_age, sensor, num_points)| PointSourceMsg {
                        frame_age,
                        sensor,
                        num_points,
                    })
                    .collect(),
            }
        })
        .collect();
    DiscoveredObjectArray { header, objects }
}

/// The discovered objects of a message, in `id` order.
pub fn from_discovered_msg(msg: &DiscoveredObjectArray) -> Result<ObjectFrame, MessageError> {
    let mut objects: Vec<(u32, DiscoveredObject)> = Vec::with_capacity(msg.objects.len());
    for o in &msg.objects {
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(value)
            } else {
                Err(MessageError::NonFinite {
                    object: o.id,
                    field,
                    value,
                })
            }
        };
        let c = &o.bbox.center.position;
        let s = &o.bbox.size;
        let fitted = FittedBox {
            centre: [finite("x", c.x)?, finite("y", c.y)?, finite("z", c.z)?],
            length_m: finite("size.x", s.x)?,
            width_m: finite("size.y", s.y)?,
            height_m: finite("size.z", s.z)?,
            yaw: finite("yaw", o.yaw)?,
            criterion_value: o.fit_cost,
        };
        let (points, point_time_s) = points_of(o.id, &o.points)?;
        objects.push((
            o.id,
            DiscoveredObject {
                fitted,
                score: finite("score", o.score)?,
                num_points: o.num_points,
                num_sensors: o.num_sensors,
                num_frames: o.num_frames,
                sources: o
                    .sources
                    .iter()
                    .map(|s| (s.frame_age, s.sensor, s.num_points))
                    .collect(),
                points,
                point_time_s,
            },
        ));
    }
    objects.sort_by_key(|(id, _)| *id);
    Ok(ObjectFrame {
        stamp_ns: msg.header.stamp.to_nanos(),
        objects: objects.into_iter().map(|(_, o)| o).collect(),
    })
}

/// A tracked object from the tracker's filtered state; the attribute from its speed (see
/// [`MotionState::classify`]).
pub fn tracked_from_track(o: &TrackOutput, stationary_speed_mps: f64) -> TrackedObject {
    let b = &o.bbox;
    let [vx, vy, vz] = o.velocity_mps;
    TrackedObject {
        track_id: o.id,
        bbox: bbox(b.center_m, [b.length_m, b.width_m, b.height_m], b.yaw_rad),
        yaw: b.yaw_rad,
        velocity: Vector3 {
            x: vx,
            y: vy,
            z: vz,
        },
        score: o.score,
        attribute: MotionState::classify(vx.hypot(vy), o.heading_resolved, stationary_speed_mps)
            .attribute_name()
            .to_owned(),
        num_points: 0,
    }
}

/// A tracked object from an online-refined box.
pub fn tracked_from_refined(b: &RefinedBox) -> TrackedObject {
    TrackedObject {
        track_id: b.track_id,
        bbox: bbox(b.centre_m, [b.length_m, b.width_m, b.height_m], b.yaw_rad),
        yaw: b.yaw_rad,
        velocity: Vector3 {
            x: b.velocity_mps[0],
            y: b.velocity_mps[1],
            z: 0.0,
        },
        score: b.score,
        attribute: b.motion.attribute_name().to_owned(),
        num_points: b.num_points,
    }
}

/// The nuScenes detection boxes of a tracked-object message (`car`, with track id).
pub fn boxes_of_tracked(msg: &TrackedObjectArray) -> Vec<DetectionBox> {
    let token = DetectionFile::token(msg.header.stamp.to_nanos());
    msg.objects
        .iter()
        .map(|o| {
            let c = &o.bbox.center.position;
            let s = &o.bbox.size;
            DetectionBox {
                sample_token: token.clone(),
                translation: [c.x, c.y, c.z],
                size: [s.y, s.x, s.z],
                rotation: DetectionBox::rotation_from_yaw(o.yaw),
                velocity: [o.velocity.x, o.velocity.y],
                detection_name: VEHICLE.to_owned(),
                detection_score: o.score,
                attribute_name: o.attribute.clone(),
                track_id: Some(o.track_id.to_string()),
                num_pts: None,
                category: None,
                heading_source: None,
            }
        })
        .collect()
}

/// The labels of one frame's objects as discovery alone gives them (no velocity, no attribute,
/// with the cluster's point count).
pub fn boxes_of_discovered(frame: &ObjectFrame) -> Vec<DetectionBox> {
    frame
        .objects
        .iter()
        .map(|o| DetectionBox {
            num_pts: Some(o.num_points),
            ..rsu_perception::refine::discovery_box(frame.stamp_ns, o)
        })
        .collect()
}

#[cfg(test)]
mod tests;
