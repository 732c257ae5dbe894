//! Property: random messages survive cdr-encoding serialize -> deserialize unchanged.
//!
//! Strings of every length 0..=9 shift the alignment of whatever follows (u32, f32, f64, nested structs),
//! which is where hand-written or derived CDR layouts break; the goldens pin the exact bytes, this covers
//! many more alignments.

use byteorder::LittleEndian;
use proptest::prelude::*;
use rsu_msgs::builtin_interfaces::{Duration, Time};
use rsu_msgs::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion, Vector3};
use rsu_msgs::rsu::{DiscoveredObject, DiscoveredObjectArray, PointSource};
use rsu_msgs::sensor_msgs::{PointCloud2, PointField};
use rsu_msgs::std_msgs::{ColorRGBA, Header};
use rsu_msgs::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use rsu_msgs::visualization_msgs::{Marker, MarkerArray, UVCoordinate};

fn text() -> impl Strategy<Value = String> {
    "[a-z_/0-9]{0,9}"
}

fn header() -> impl Strategy<Value = Header> {
    (any::<i32>(), 0..1_000_000_000_u32, text()).prop_map(|(sec, nanosec, frame_id)| Header {
        stamp: Time { sec, nanosec },
        frame_id,
    })
}

fn finite() -> impl Strategy<Value = f64> {
    -1.0e6..1.0e6_f64
}

fn pose() -> impl Strategy<Value = Pose> {
    (
        finite(),
        finite(),
        finite(),
        finite(),
        finite(),
        finite(),
        finite(),
    )
        .prop_map(|(x, y, z, qx, qy, qz, qw)| Pose {
            position: Point { x, y, z },
            orientation: Quaternion {
                x: qx,
                y: qy,
                z: qz,
                w: qw,
            },
        })
}

fn bbox() -> impl Strategy<Value = BoundingBox3D> {
    (pose(), finite(), finite(), finite()).prop_map(|(center, x, y, z)| BoundingBox3D {
        center,
        size: Vector3 { x, y, z },
    })
}

fn cloud() -> impl Strategy<Value = PointCloud2> {
    let field = (text(), any::<u32>(), 1..=8_u8, any::<u32>()).prop_map(
        |(name, offset, datatype, count)| PointField {
            name,
            offset,
            datatype,
            count,
        },
    );
    (
        header(),
        any::<u32>(),
        prop::collection::vec(field, 0..4),
        any::<bool>(),
        prop::collection::vec(any::<u8>(), 0..40),
        any::<bool>(),
    )
        .prop_map(
            |(header, width, fields, is_bigendian, data, is_dense)| PointCloud2 {
                header,
                height: 1,
                width,
                fields,
                is_bigendian,
                point_step: 3,
                row_step: 7,
                data,
                is_dense,
            },
        )
}

fn detection() -> impl Strategy<Value = Detection3D> {
    let hypothesis = (text(), finite(), pose(), finite()).prop_map(|(class_id, score, pose, c)| {
        let mut covariance = [0.0; 36];
        covariance
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = c * i as f64);
        ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis { class_id, score },
            pose: PoseWithCovariance { pose, covariance },
        }
    });
    (
        header(),
        prop::collection::vec(hypothesis, 0..3),
        bbox(),
        text(),
    )
        .prop_map(|(header, results, bbox, id)| Detection3D {
            header,
            results,
            bbox,
            id,
        })
}

fn marker() -> impl Strategy<Value = Marker> {
    (
        header(),
        text(),
        any::<i32>(),
        0..13_i32,
        any::<bool>(),
        prop::collection::vec((finite(), finite()), 0..3),
        text(),
        prop::collection::vec(any::<u8>(), 0..9),
    )
        .prop_map(|(header, ns, id, kind, locked, pts, text, mesh)| {
            let mut m = Marker {
                header,
                ns,
                id,
                r#type: kind,
                frame_locked: locked,
                text,
                ..Marker::default()
            };
            m.points = pts.iter().map(|&(x, y)| Point { x, y, z: 0.5 }).collect();
            m.colors = pts
                .iter()
                .map(|_| ColorRGBA {
                    r: 0.5,
                    g: 0.25,
                    b: 1.0,
                    a: 1.0,
                })
                .collect();
            m.uv_coordinates = pts
                .iter()
                .map(|&(u, _)| UVCoordinate {
                    u: u as f32,
                    v: 0.0,
                })
                .collect();
            m.lifetime = Duration {
                sec: id,
                nanosec: 7,
            };
            m.mesh_file.data = mesh;
            m
        })
}

fn round_trips<T>(msg: &T) -> Result<(), TestCaseError>
where
    T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let bytes = cdr_encoding::to_vec::<T, LittleEndian>(msg)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let (back, consumed) = cdr_encoding::from_bytes::<T, LittleEndian>(&bytes)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(consumed, bytes.len());
    prop_assert_eq!(&back, msg);
    Ok(())
}

proptest! {
    #[test]
    fn detection3darray_round_trips(header in header(), detections in prop::collection::vec(detection(), 0..4)) {
        round_trips(&Detection3DArray { header, detections })?;
    }

    #[test]
    fn markerarray_round_trips(markers in prop::collection::vec(marker(), 0..4)) {
        round_trips(&MarkerArray { markers })?;
    }

    #[test]
    fn discoveredobjectarray_round_trips(
        header in header(),
        objects in prop::collection::vec(
            ((any::<u32>(), bbox(), any::<f64>().prop_filter("not NaN", |s| !s.is_nan()),
             prop::collection::vec(text(), 0..3), any::<u32>(), any::<u32>(), cloud()),
             (any::<f64>().prop_filter("not NaN", |y| !y.is_nan()),
              any::<f64>().prop_filter("not NaN", |c| !c.is_nan()), any::<u32>(),
              prop::collection::vec((any::<u8>(), any::<u8>(), any::<u32>()), 0..4))),
            0..3,
        ),
    ) {
        let objects = objects
            .into_iter()
            .map(|((id, bbox, score, source_sensors, num_points, num_frames, points),
                   (yaw, fit_cost, num_sensors, sources))| DiscoveredObject {
                id, bbox, score, source_sensors, num_points, num_frames, points, yaw, fit_cost,
                num_sensors,
                sources: sources
                    .into_iter()
                    .map(|(frame_age, sensor, num_points)| PointSource { frame_age, sensor, num_points })
                    .collect(),
            })
            .collect();
        round_trips(&DiscoveredObjectArray { header, objects })?;
    }
}
