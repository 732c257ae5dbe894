//! `sensor_msgs/PointCloud2` <-> [`Cloud`] codec: the edge where LiDAR bytes become structure-of-arrays.
//!
//! Decoding resolves a [`CloudLayout`] once from `fields` (offsets and datatypes of x/y/z and the
//! optional intensity, ring and time channels), then walks the rows. Any field order, padding and
//! numeric datatype is accepted; organised clouds (`height > 1`, rows possibly padded) too. Points
//! with a non-finite coordinate (NaN/inf) or all three coordinates exactly zero (the Ouster driver's
//! "no return") are dropped and counted in [`DecodeStats`]. Malformed messages are a typed
//! [`DecodeError`] naming the problem, never a panic.
//!
//! Channel mapping by field name (the first name present wins):
//! - intensity: `intensity`, `reflectance` (Ouster `reflectivity` is not intensity and is ignored);
//! - ring: `ring`, `line` (Livox);
//! - time offset: `t` (Ouster, u32 ns), `time` (Velodyne, f32 seconds), `offset_time` (Livox, u32 ns),
//!   `time_offset_ns`. Integer datatypes are nanoseconds, float datatypes seconds, converted to
//!   nanoseconds; negative or too large offsets saturate into `0..=u32::MAX` and are counted. Absolute
//!   timestamps (Hesai `timestamp`, f64 seconds since the epoch) are not offsets and are not mapped.
//!
//! Big-endian data is rejected with [`DecodeError::UnsupportedBigEndian`]: no driver this project
//! meets sends it, and silently byte-swapping untested paths would be worse than a clear error.
//!
//! Encoding: [`encode_ouster`] writes the Ouster ROS 2 driver's exact 48-byte point layout,
//! [`encode_xyzi`] a plain 16-byte x,y,z,intensity layout, and [`encode_with_fields`] any layout
//! the decoder accepts.

mod cloud;
mod encode;

pub use cloud::{ChannelLengthError, Cloud};
pub use encode::{EncodeError, encode_ouster, encode_with_fields, encode_xyzi, ouster_fields};

use crate::sensor_msgs::{PointCloud2, PointField};

/// Field names read as intensity, in priority order.
pub const INTENSITY_NAMES: [&str; 2] = ["intensity", "reflectance"];
/// Field names read as ring (beam index), in priority order.
pub const RING_NAMES: [&str; 2] = ["ring", "line"];
/// Field names read as per-point time offset, in priority order.
pub const TIME_NAMES: [&str; 4] = ["t", "time", "offset_time", "time_offset_ns"];

/// A PointField numeric datatype.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Scalar {
    /// int8.
    I8,
    /// uint8.
    U8,
    /// int16.
    I16,
    /// uint16.
    U16,
    /// int32.
    I32,
    /// uint32.
    U32,
    /// float32.
    F32,
    /// float64.
    F64,
}

impl Scalar {
    /// Every datatype, in PointField constant order.
    pub const ALL: [Scalar; 8] = [
        Scalar::I8,
        Scalar::U8,
        Scalar::I16,
        Scalar::U16,
        Scalar::I32,
        Scalar::U32,
        Scalar::F32,
        Scalar::F64,
    ];

    /// The datatype for a PointField constant, `None` when unknown.
    pub fn from_datatype(datatype: u8) -> Option<Self> {
        Some(match datatype {
            PointField::INT8 => Scalar::I8,
            PointField::UINT8 => Scalar::U8,
            PointField::INT16 => Scalar::I16,
            PointField::UINT16 => Scalar::U16,
            PointField::INT32 => Scalar::I32,
            PointField::UINT32 => Scalar::U32,
            PointField::FLOAT32 => Scalar::F32,
            PointField::FLOAT64 => Scalar::F64,
            _ => return None,
        })
    }

    /// The PointField constant of this datatype.
    pub fn datatype(self) -> u8 {
        match self {
            Scalar::I8 => PointField::INT8,
            Scalar::U8 => PointField::UINT8,
            Scalar::I16 => PointField::INT16,
            Scalar::U16 => PointField::UINT16,
            Scalar::I32 => PointField::INT32,
            Scalar::U32 => PointField::UINT32,
            Scalar::F32 => PointField::FLOAT32,
            Scalar::F64 => PointField::FLOAT64,
        }
    }

    /// Size of one element in bytes.
    pub fn size_bytes(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// True for float32 and float64.
    pub fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Reads one little-endian value at `off` as f64 (exact for every integer datatype).
    ///
    /// The caller guarantees `off + size_bytes() <= bytes.len()` (the layout was validated).
    #[inline]
    fn read_f64(self, bytes: &[u8], off: usize) -> f64 {
        match self {
            Scalar::I8 => f64::from(bytes[off] as i8),
            Scalar::U8 => f64::from(bytes[off]),
            Scalar::I16 => f64::from(i16::from_le_bytes(arr(bytes, off))),
            Scalar::U16 => f64::from(u16::from_le_bytes(arr(bytes, off))),
            Scalar::I32 => f64::from(i32::from_le_bytes(arr(bytes, off))),
            Scalar::U32 => f64::from(u32::from_le_bytes(arr(bytes, off))),
            Scalar::F32 => f64::from(f32::from_le_bytes(arr(bytes, off))),
            Scalar::F64 => f64::from_le_bytes(arr(bytes, off)),
        }
    }

    /// Writes `v` little-endian at `off`; integers are rounded and saturate at their range.
    #[inline]
    fn write_f64(self, bytes: &mut [u8], off: usize, v: f64) {
        let n = self.size_bytes();
        let dst = &mut bytes[off..off + n];
        match self {
            Scalar::I8 => dst.copy_from_slice(&(v.round() as i8).to_le_bytes()),
            Scalar::U8 => dst.copy_from_slice(&(v.round() as u8).to_le_bytes()),
            Scalar::I16 => dst.copy_from_slice(&(v.round() as i16).to_le_bytes()),
            Scalar::U16 => dst.copy_from_slice(&(v.round() as u16).to_le_bytes()),
            Scalar::I32 => dst.copy_from_slice(&(v.round() as i32).to_le_bytes()),
            Scalar::U32 => dst.copy_from_slice(&(v.round() as u32).to_le_bytes()),
            Scalar::F32 => dst.copy_from_slice(&(v as f32).to_le_bytes()),
            Scalar::F64 => dst.copy_from_slice(&v.to_le_bytes()),
        }
    }
}

/// `N` bytes at `off` as an array (bounds guaranteed by the validated layout).
#[inline(always)]
fn arr<const N: usize>(bytes: &[u8], off: usize) -> [u8; N] {
    let mut a = [0_u8; N];
    a.copy_from_slice(&bytes[off..off + N]);
    a
}

/// Where one channel sits inside a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldSlot {
    /// Byte offset within the point.
    pub offset: usize,
    /// Element datatype.
    pub scalar: Scalar,
}

/// Byte layout of a PointCloud2's points, resolved once from `fields` and `point_step`.
///
/// Reusable for every frame with the same fields and point step (see [`Decoder`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CloudLayout {
    /// Bytes per point.
    pub point_step: usize,
    /// The x coordinate.
    pub x: FieldSlot,
    /// The y coordinate.
    pub y: FieldSlot,
    /// The z coordinate.
    pub z: FieldSlot,
    /// Intensity, when a field of [`INTENSITY_NAMES`] is present.
    pub intensity: Option<FieldSlot>,
    /// Ring, when a field of [`RING_NAMES`] is present.
    pub ring: Option<FieldSlot>,
    /// Time offset, when a field of [`TIME_NAMES`] is present (float: seconds, integer: ns).
    pub time: Option<FieldSlot>,
}

/// Which optional channels to decode (xyz is always decoded).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeOptions {
    /// Keep intensity when the cloud has it.
    pub intensity: bool,
    /// Keep ring when the cloud has it.
    pub ring: bool,
    /// Keep the per-point time offset when the cloud has it.
    pub time: bool,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        Self {
            intensity: true,
            ring: true,
            time: true,
        }
    }
}

impl DecodeOptions {
    /// xyz and intensity only (the common fast case).
    pub fn xyz_intensity() -> Self {
        Self {
            intensity: true,
            ring: false,
            time: false,
        }
    }
}

/// What a decode kept and dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Points in the message (`width * height`).
    pub total_points: usize,
    /// Points kept in the cloud.
    pub kept_points: usize,
    /// Points dropped because a coordinate was NaN or infinite.
    pub dropped_non_finite: usize,
    /// Points dropped because x, y and z were all exactly zero (no return).
    pub dropped_zero: usize,
    /// Kept points whose time offset was outside `0..=u32::MAX` ns and was saturated.
    pub time_saturated: usize,
}

/// A PointCloud2 that cannot be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// `point_step` is zero.
    #[error("point_step is 0")]
    ZeroPointStep,
    /// `is_bigendian` is set.
    #[error("unsupported big-endian point data")]
    UnsupportedBigEndian,
    /// A field's datatype is not one of the PointField constants.
    #[error("field `{name}` has unknown datatype {datatype}")]
    UnknownDatatype {
        /// Field name.
        name: String,
        /// The datatype byte.
        datatype: u8,
    },
    /// A field extends past the end of the point.
    #[error(
        "field `{name}` (offset {offset}, {size_bytes} bytes) extends past point_step {point_step}"
    )]
    FieldPastPointStep {
        /// Field name.
        name: String,
        /// Byte offset of the field.
        offset: u32,
        /// Bytes the field occupies (`count * size`).
        size_bytes: u64,
        /// Bytes per point.
        point_step: u32,
    },
    /// A channel field has `count != 1`.
    #[error("field `{name}` has count {count}, expected 1")]
    BadCount {
        /// Field name.
        name: String,
        /// Its count.
        count: u32,
    },
    /// Two fields share a name.
    #[error("field `{name}` appears more than once")]
    DuplicateField {
        /// Field name.
        name: String,
    },
    /// A coordinate field is missing.
    #[error("required field `{name}` is missing")]
    MissingField {
        /// `x`, `y` or `z`.
        name: &'static str,
    },
    /// `row_step` is smaller than `width * point_step`.
    #[error("row_step {row_step} is smaller than width {width} * point_step {point_step}")]
    RowStepTooSmall {
        /// Bytes per row.
        row_step: u32,
        /// Points per row.
        width: u32,
        /// Bytes per point.
        point_step: u32,
    },
    /// `data.len()` differs from `row_step * height`.
    #[error("data has {len} bytes, expected row_step * height = {expected}")]
    DataLengthMismatch {
        /// Actual data length.
        len: usize,
        /// `row_step * height`.
        expected: u64,
    },
}

impl CloudLayout {
    /// Resolves the layout from a message's `fields` and `point_step`, validating every field.
    pub fn resolve(
        fields: &[PointField],
        point_step: u32,
        is_bigendian: bool,
    ) -> Result<Self, DecodeError> {
        if point_step == 0 {
            return Err(DecodeError::ZeroPointStep);
        }
        if is_bigendian {
            return Err(DecodeError::UnsupportedBigEndian);
        }
        for (i, f) in fields.iter().enumerate() {
            let Some(scalar) = Scalar::from_datatype(f.datatype) else {
                return Err(DecodeError::UnknownDatatype {
                    name: f.name.clone(),
                    datatype: f.datatype,
                });
            };
            let size_bytes = u64::from(f.count) * scalar.size_bytes() as u64;
            if u64::from(f.offset) + size_bytes > u64::from(point_step) {
                return Err(DecodeError::FieldPastPointStep {
                    name: f.name.clone(),
                    offset: f.offset,
                    size_bytes,
                    point_step,
                });
            }
            if fields[..i].iter().any(|g| g.name == f.name) {
                return Err(DecodeError::DuplicateField {
                    name: f.name.clone(),
                });
            }
        }
        let slot = |name: &str| -> Result<Option<FieldSlot>, DecodeError> {
            let Some(f) = fields.iter().find(|f| f.name == name) else {
                return Ok(None);
            };
            if f.count != 1 {
                return Err(DecodeError::BadCount {
                    name: f.name.clone(),
                    count: f.count,
                });
            }
            // Datatype validated above.
            let scalar = Scalar::from_datatype(f.datatype).ok_or(DecodeError::UnknownDatatype {
                name: f.name.clone(),
                datatype: f.datatype,
            })?;
            Ok(Some(FieldSlot {
                offset: f.offset as usize,
                scalar,
            }))
        };
        let first_of = |names: &[&str]| -> Result<Option<FieldSlot>, DecodeError> {
            for n in names {
                if let Some(s) = slot(n)? {
                    return Ok(Some(s));
                }
            }
            Ok(None)
        };
        let x = slot("x")?.ok_or(DecodeError::MissingField { name: "x" })?;
        let y = slot("y")?.ok_or(DecodeError::MissingField { name: "y" })?;
        let z = slot("z")?.ok_or(DecodeError::MissingField { name: "z" })?;
        Ok(Self {
            point_step: point_step as usize,
            x,
            y,
            z,
            intensity: first_of(&INTENSITY_NAMES)?,
            ring: first_of(&RING_NAMES)?,
            time: first_of(&TIME_NAMES)?,
        })
    }

    /// Offset of x when x, y, z are float32 at consecutive offsets (the fast path), else `None`.
    pub fn contiguous_f32_xyz(&self) -> Option<usize> {
        let o = self.x.offset;
        let f32_at = |s: FieldSlot, off: usize| s.scalar == Scalar::F32 && s.offset == off;
        (self.x.scalar == Scalar::F32 && f32_at(self.y, o + 4) && f32_at(self.z, o + 8))
            .then_some(o)
    }
}

/// Checks `row_step`, `width` and `data.len()` against `point_step`.
fn check_geometry(msg: &PointCloud2) -> Result<(), DecodeError> {
    if u64::from(msg.row_step) < u64::from(msg.width) * u64::from(msg.point_step) {
        return Err(DecodeError::RowStepTooSmall {
            row_step: msg.row_step,
            width: msg.width,
            point_step: msg.point_step,
        });
    }
    let expected = u64::from(msg.row_step) * u64::from(msg.height);
    if msg.data.len() as u64 != expected {
        return Err(DecodeError::DataLengthMismatch {
            len: msg.data.len(),
            expected,
        });
    }
    Ok(())
}

/// Decodes a PointCloud2 of any valid layout into a [`Cloud`], dropping and counting invalid points.
pub fn decode(
    msg: &PointCloud2,
    options: DecodeOptions,
) -> Result<(Cloud, DecodeStats), DecodeError> {
    let layout = CloudLayout::resolve(&msg.fields, msg.point_step, msg.is_bigendian)?;
    decode_with_layout(msg, &layout, options)
}

/// Decodes with a layout resolved earlier from the same `fields` and `point_step` (see [`Decoder`]).
///
/// The message's geometry (`row_step`, `height`, data length) is still checked. A layout that does not
/// belong to the message cannot cause a panic, but decodes garbage; [`Decoder`] guards this.
pub fn decode_with_layout(
    msg: &PointCloud2,
    layout: &CloudLayout,
    options: DecodeOptions,
) -> Result<(Cloud, DecodeStats), DecodeError> {
    if layout.point_step != msg.point_step as usize {
        // A stale layout: re-resolve rather than read out of step.
        let fresh = CloudLayout::resolve(&msg.fields, msg.point_step, msg.is_bigendian)?;
        return decode_with_layout(msg, &fresh, options);
    }
    check_geometry(msg)?;
    let width = msg.width as usize;
    let height = msg.height as usize;
    let step = layout.point_step;
    // `check_geometry` bounds width * height by data.len() (point_step >= 1) unless one is 0.
    let total = width.checked_mul(height).unwrap_or(0);
    let intensity = layout.intensity.filter(|_| options.intensity);
    let ring = layout.ring.filter(|_| options.ring);
    let time = layout.time.filter(|_| options.time);
    let mut cloud =
        Cloud::with_capacity(total, intensity.is_some(), ring.is_some(), time.is_some());
    let mut stats = DecodeStats {
        total_points: total,
        ..DecodeStats::default()
    };
    if total == 0 {
        // No rows to walk: a zero width with a huge height (row_step 0, no data) must not loop
        // over billions of empty rows.
        return Ok((cloud, stats));
    }
    let row_bytes = width * step;
    let row_step = msg.row_step as usize;
    for r in 0..height {
        let start = r * row_step;
        let row = &msg.data[start..start + row_bytes];
        match layout.contiguous_f32_xyz() {
            Some(o) if ring.is_none() && time.is_none() => match intensity {
                Some(FieldSlot {
                    offset: io,
                    scalar: Scalar::F32,
                }) => decode_row_fast_xyzi(row, step, o, io, &mut cloud, &mut stats),
                None => decode_row_fast_xyz(row, step, o, &mut cloud, &mut stats),
                Some(_) => {
                    decode_row_generic(row, layout, intensity, ring, time, &mut cloud, &mut stats)
                }
            },
            Some(o) if native_channels(intensity, ring, time) => {
                decode_row_fast_native(row, step, o, intensity, ring, time, &mut cloud, &mut stats)
            }
            _ => decode_row_generic(row, layout, intensity, ring, time, &mut cloud, &mut stats),
        }
    }
    stats.kept_points = cloud.len();
    Ok((cloud, stats))
}

/// Classifies a point: `Some(true)` keep, else counts the drop and returns false.
#[inline(always)]
fn keep_point(p: [f32; 3], stats: &mut DecodeStats) -> bool {
    if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
        stats.dropped_non_finite += 1;
        false
    } else if p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0 {
        stats.dropped_zero += 1;
        false
    } else {
        true
    }
}

#[inline(always)]
fn read_xyz_f32(pt: &[u8], o: usize) -> [f32; 3] {
    let b: [u8; 12] = arr(pt, o);
    [
        f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        f32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        f32::from_le_bytes([b[8], b[9], b[10], b[11]]),
    ]
}

/// Fast path: float32 contiguous xyz plus float32 intensity.
fn decode_row_fast_xyzi(
    row: &[u8],
    step: usize,
    o: usize,
    io: usize,
    cloud: &mut Cloud,
    stats: &mut DecodeStats,
) {
    for pt in row.chunks_exact(step) {
        let p = read_xyz_f32(pt, o);
        if keep_point(p, stats) {
            cloud.xyz.push(p);
            cloud.intensity.push(f32::from_le_bytes(arr(pt, io)));
        }
    }
}

/// Fast path: float32 contiguous xyz only.
fn decode_row_fast_xyz(
    row: &[u8],
    step: usize,
    o: usize,
    cloud: &mut Cloud,
    stats: &mut DecodeStats,
) {
    for pt in row.chunks_exact(step) {
        let p = read_xyz_f32(pt, o);
        if keep_point(p, stats) {
            cloud.xyz.push(p);
        }
    }
}

/// True when every kept channel has its native Cloud datatype (f32 intensity, u16 ring, u32 ns time),
/// as in the Ouster driver's layout.
fn native_channels(
    intensity: Option<FieldSlot>,
    ring: Option<FieldSlot>,
    time: Option<FieldSlot>,
) -> bool {
    intensity.is_none_or(|s| s.scalar == Scalar::F32)
        && ring.is_none_or(|s| s.scalar == Scalar::U16)
        && time.is_none_or(|s| s.scalar == Scalar::U32)
}

/// Fast path: float32 contiguous xyz plus channels already in their Cloud datatype.
#[allow(clippy::too_many_arguments)]
fn decode_row_fast_native(
    row: &[u8],
    step: usize,
    o: usize,
    intensity: Option<FieldSlot>,
    ring: Option<FieldSlot>,
    time: Option<FieldSlot>,
    cloud: &mut Cloud,
    stats: &mut DecodeStats,
) {
    let (io, ro, to) = (
        intensity.map(|s| s.offset),
        ring.map(|s| s.offset),
        time.map(|s| s.offset),
    );
    for pt in row.chunks_exact(step) {
        let p = read_xyz_f32(pt, o);
        if !keep_point(p, stats) {
            continue;
        }
        cloud.xyz.push(p);
        if let Some(io) = io {
            cloud.intensity.push(f32::from_le_bytes(arr(pt, io)));
        }
        if let Some(ro) = ro {
            cloud.ring.push(u16::from_le_bytes(arr(pt, ro)));
        }
        if let Some(to) = to {
            cloud.time_offset_ns.push(u32::from_le_bytes(arr(pt, to)));
        }
    }
}

/// Converts a raw time value (float: seconds, integer: ns) to saturated nanoseconds.
#[inline]
fn time_to_ns(raw: f64, scalar: Scalar, stats: &mut DecodeStats) -> u32 {
    let ns = if scalar.is_float() {
        (raw * 1e9).round()
    } else {
        raw
    };
    if !(0.0..=f64::from(u32::MAX)).contains(&ns) {
        stats.time_saturated += 1;
    }
    // `as` saturates (and maps NaN to 0).
    ns as u32
}

/// Any layout, any datatype.
fn decode_row_generic(
    row: &[u8],
    layout: &CloudLayout,
    intensity: Option<FieldSlot>,
    ring: Option<FieldSlot>,
    time: Option<FieldSlot>,
    cloud: &mut Cloud,
    stats: &mut DecodeStats,
) {
    let read = |pt: &[u8], s: FieldSlot| s.scalar.read_f64(pt, s.offset);
    for pt in row.chunks_exact(layout.point_step) {
        let p = [
            read(pt, layout.x) as f32,
            read(pt, layout.y) as f32,
            read(pt, layout.z) as f32,
        ];
        if !keep_point(p, stats) {
            continue;
        }
        cloud.xyz.push(p);
        if let Some(s) = intensity {
            cloud.intensity.push(read(pt, s) as f32);
        }
        if let Some(s) = ring {
            cloud.ring.push(read(pt, s) as u16);
        }
        if let Some(s) = time {
            cloud
                .time_offset_ns
                .push(time_to_ns(read(pt, s), s.scalar, stats));
        }
    }
}

/// A decoder that caches the resolved [`CloudLayout`] between frames with the same fields.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    /// Channels to keep.
    pub options: DecodeOptions,
    cache: Option<(Vec<PointField>, u32, CloudLayout)>,
}

impl Decoder {
    /// A decoder keeping the channels named by `options`.
    pub fn new(options: DecodeOptions) -> Self {
        Self {
            options,
            cache: None,
        }
    }

    /// Decodes one message, resolving the layout only when fields or point step changed.
    pub fn decode(&mut self, msg: &PointCloud2) -> Result<(Cloud, DecodeStats), DecodeError> {
        let hit =
            matches!(&self.cache, Some((f, s, _)) if *s == msg.point_step && *f == msg.fields);
        if hit && msg.is_bigendian {
            // The cache key has no byte order; a miss is checked by `resolve`, in its order
            // (a hit has a non-zero point_step, so both paths name the same problem).
            return Err(DecodeError::UnsupportedBigEndian);
        }
        if !hit {
            let layout = CloudLayout::resolve(&msg.fields, msg.point_step, msg.is_bigendian)?;
            self.cache = Some((msg.fields.clone(), msg.point_step, layout));
        }
        match &self.cache {
            Some((_, _, layout)) => decode_with_layout(msg, layout, self.options),
            None => decode(msg, self.options),
        }
    }
}

#[cfg(test)]
mod tests;
