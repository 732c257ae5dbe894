//! Encoding a [`Cloud`] back into PointCloud2 bytes.

use super::{ChannelLengthError, Cloud, CloudLayout, DecodeError, FieldSlot};
use crate::sensor_msgs::{PointCloud2, PointField};
use crate::std_msgs::Header;

/// Bytes per point of the Ouster ROS 2 driver's `ouster_ros::Point` (EIGEN_ALIGN16).
pub const OUSTER_POINT_STEP: u32 = 48;

/// A cloud that cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The cloud's channels have inconsistent lengths.
    #[error(transparent)]
    Channels(#[from] ChannelLengthError),
    /// The requested fields do not form a decodable layout.
    #[error("invalid layout: {0}")]
    Layout(#[from] DecodeError),
    /// `height * width` differs from the number of points.
    #[error("shape {height} x {width} does not hold {points} points")]
    Shape {
        /// Rows requested.
        height: u32,
        /// Points per row requested.
        width: u32,
        /// Points in the cloud.
        points: usize,
    },
    /// The cloud is too large for PointCloud2's u32 sizes.
    #[error("cloud of {points} points with point_step {point_step} overflows u32 sizes")]
    TooLarge {
        /// Points in the cloud.
        points: usize,
        /// Bytes per point.
        point_step: u32,
    },
}

fn field(name: &str, offset: u32, datatype: u8) -> PointField {
    PointField {
        name: name.to_owned(),
        offset,
        datatype,
        count: 1,
    }
}

/// The Ouster ROS 2 driver's fields (`ouster_ros::Point`, point_step 48):
/// x,y,z f32 @0,4,8; intensity f32 @16; t u32 @20 (ns); reflectivity u16 @24; ring u16 @26;
/// ambient u16 @28; range u32 @32 (mm).
pub fn ouster_fields() -> Vec<PointField> {
    vec![
        field("x", 0, PointField::FLOAT32),
        field("y", 4, PointField::FLOAT32),
        field("z", 8, PointField::FLOAT32),
        field("intensity", 16, PointField::FLOAT32),
        field("t", 20, PointField::UINT32),
        field("reflectivity", 24, PointField::UINT16),
        field("ring", 26, PointField::UINT16),
        field("ambient", 28, PointField::UINT16),
        field("range", 32, PointField::UINT32),
    ]
}

/// Rows and columns: `(height, width)` when they hold every point, else one unorganised row.
fn shape(points: usize, height: u32, width: u32) -> (u32, u32) {
    if u64::from(height) * u64::from(width) == points as u64 && height > 0 {
        (height, width)
    } else {
        (1, points as u32)
    }
}

fn sizes(points: usize, point_step: u32, width: u32) -> Result<u32, EncodeError> {
    let too_large = EncodeError::TooLarge { points, point_step };
    let total = (points as u64)
        .checked_mul(u64::from(point_step))
        .ok_or(too_large.clone())?;
    let row = u64::from(width) * u64::from(point_step);
    if total > u64::from(u32::MAX) || points > u32::MAX as usize {
        return Err(too_large);
    }
    Ok(row as u32)
}

/// Encodes in the Ouster driver's exact 48-byte layout.
///
/// Organised as `height x width` when that equals the point count, else one row of all points.
/// Missing channels are written as 0; `range` is the Euclidean norm in millimetres (0 for a no-return);
/// `reflectivity` and `ambient` are 0 (a [`Cloud`] does not carry them). `is_dense` is true when every
/// point is finite.
pub fn encode_ouster(
    cloud: &Cloud,
    header: Header,
    height: u32,
    width: u32,
) -> Result<PointCloud2, EncodeError> {
    cloud.validate()?;
    let n = cloud.len();
    let (height, width) = shape(n, height, width);
    let row_step = sizes(n, OUSTER_POINT_STEP, width)?;
    let mut data = vec![0_u8; n * OUSTER_POINT_STEP as usize];
    let mut dense = true;
    for (i, pt) in data
        .chunks_exact_mut(OUSTER_POINT_STEP as usize)
        .enumerate()
    {
        let p = cloud.xyz[i];
        dense &= p.iter().all(|v| v.is_finite());
        pt[0..4].copy_from_slice(&p[0].to_le_bytes());
        pt[4..8].copy_from_slice(&p[1].to_le_bytes());
        pt[8..12].copy_from_slice(&p[2].to_le_bytes());
        if let Some(v) = cloud.intensity.get(i) {
            pt[16..20].copy_from_slice(&v.to_le_bytes());
        }
        if let Some(v) = cloud.time_offset_ns.get(i) {
            pt[20..24].copy_from_slice(&v.to_le_bytes());
        }
        if let Some(v) = cloud.ring.get(i) {
            pt[26..28].copy_from_slice(&v.to_le_bytes());
        }
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let range_mm = ((x * x + y * y + z * z).sqrt() * 1000.0).round() as u32;
        pt[32..36].copy_from_slice(&range_mm.to_le_bytes());
    }
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields: ouster_fields(),
        is_bigendian: false,
        point_step: OUSTER_POINT_STEP,
        row_step,
        data,
        is_dense: dense,
    })
}

/// Encodes as an unorganised cloud of float32 x, y, z, intensity (point_step 16; intensity 0 when absent).
pub fn encode_xyzi(cloud: &Cloud, header: Header) -> Result<PointCloud2, EncodeError> {
    let fields = vec![
        field("x", 0, PointField::FLOAT32),
        field("y", 4, PointField::FLOAT32),
        field("z", 8, PointField::FLOAT32),
        field("intensity", 12, PointField::FLOAT32),
    ];
    encode_with_fields(cloud, header, fields, 16, 1, cloud.len() as u32)
}

/// Encodes into any layout [`CloudLayout::resolve`] accepts, `height x width` (must equal the point count).
///
/// Each channel is written into the field the decoder would read it from, converted to the field's
/// datatype (integers rounded and saturated; time as ns for integer fields, seconds for float fields).
/// Channels the cloud lacks and fields with no channel are zero. Rows are unpadded
/// (`row_step = width * point_step`).
pub fn encode_with_fields(
    cloud: &Cloud,
    header: Header,
    fields: Vec<PointField>,
    point_step: u32,
    height: u32,
    width: u32,
) -> Result<PointCloud2, EncodeError> {
    cloud.validate()?;
    let layout = CloudLayout::resolve(&fields, point_step, false)?;
    let n = cloud.len();
    if u64::from(height) * u64::from(width) != n as u64 {
        return Err(EncodeError::Shape {
            height,
            width,
            points: n,
        });
    }
    let row_step = sizes(n, point_step, width)?;
    let step = point_step as usize;
    let mut data = vec![0_u8; n * step];
    let put = |pt: &mut [u8], s: FieldSlot, v: f64| s.scalar.write_f64(pt, s.offset, v);
    let mut dense = true;
    for (i, pt) in data.chunks_exact_mut(step).enumerate() {
        let p = cloud.xyz[i];
        dense &= p.iter().all(|v| v.is_finite());
        put(pt, layout.x, f64::from(p[0]));
        put(pt, layout.y, f64::from(p[1]));
        put(pt, layout.z, f64::from(p[2]));
        if let (Some(s), Some(v)) = (layout.intensity, cloud.intensity.get(i)) {
            put(pt, s, f64::from(*v));
        }
        if let (Some(s), Some(v)) = (layout.ring, cloud.ring.get(i)) {
            put(pt, s, f64::from(*v));
        }
        if let (Some(s), Some(v)) = (layout.time, cloud.time_offset_ns.get(i)) {
            let raw = if s.scalar.is_float() {
                f64::from(*v) * 1e-9
            } else {
                f64::from(*v)
            };
            put(pt, s, raw);
        }
    }
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian: false,
        point_step,
        row_step,
        data,
        is_dense: dense,
    })
}
