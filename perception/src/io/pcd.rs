//! PCD (Point Cloud Data, PCL) reader: `ascii`, `binary` and `binary_compressed`.
//!
//! Header keys: VERSION, FIELDS (or COLUMNS), SIZE, TYPE, COUNT (default 1), WIDTH, HEIGHT (default 1),
//! VIEWPOINT (default identity), POINTS (default WIDTH * HEIGHT), DATA. Keys are case-insensitive,
//! `#` comments, blank lines and unknown keys are skipped. Errors carry the 1-based line number.
//!
//! SIZE quirks: in `ascii` data, values are parsed by TYPE and SIZE is recorded but not trusted (the
//! TUMTraf S110 files declare `ring` with SIZE 1 while the driver's ring is u16: harmless in ascii).
//! In `binary` and `binary_compressed` data SIZE defines the byte layout, so it is authoritative: a SIZE
//! that TYPE cannot have (`F` other than 4 or 8; `I`/`U` other than 1, 2, 4, 8) is
//! [`PcdError::BadSize`], and data whose length disagrees with the declared sizes is
//! [`PcdError::DataLength`].
//!
//! Channels: `x`, `y`, `z` (required), intensity from `intensity` / `reflectance` / `i`, ring from
//! `ring`, time offset from `t` / `time` / `offset_time` (integer types are ns, float types seconds).
//! Every other scalar field is returned in [`PcdCloud::extra`]. Points with a non-finite coordinate
//! (organised PCL clouds pad with NaN) are dropped and counted; all-zero points are kept.
//!
//! Sizes: a header can claim anything, so every size derived from it (SIZE x COUNT per field, the
//! record, WIDTH x HEIGHT, POINTS x record, the two sizes of a `binary_compressed` block) is computed
//! with checked arithmetic and compared with the bytes actually present before anything is
//! allocated. Memory use is bounded by a small multiple of the input size (for `binary_compressed`,
//! of what the block can expand to: at most [`lzf::MAX_EXPANSION`] times its size).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::lzf::{self, LzfError};
use crate::cloud::Cloud;

/// Field names read as intensity, in priority order.
pub const INTENSITY_NAMES: [&str; 3] = ["intensity", "reflectance", "i"];
/// Field names read as ring.
pub const RING_NAMES: [&str; 1] = ["ring"];
/// Field names read as time offset, in priority order.
pub const TIME_NAMES: [&str; 3] = ["t", "time", "offset_time"];

/// A PCD field's TYPE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdType {
    /// `I`: signed integer.
    Signed,
    /// `U`: unsigned integer.
    Unsigned,
    /// `F`: IEEE float.
    Float,
}

/// One PCD field as declared by the header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcdField {
    /// Name from FIELDS.
    pub name: String,
    /// SIZE in bytes of one element.
    pub size_bytes: usize,
    /// TYPE.
    pub kind: PcdType,
    /// COUNT of elements.
    pub count: usize,
}

/// How the point data is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdEncoding {
    /// Whitespace-separated text, one point per line.
    Ascii,
    /// Packed little-endian records (array of structures).
    Binary,
    /// LZF-compressed, field by field (structure of arrays).
    BinaryCompressed,
}

impl PcdEncoding {
    /// The DATA keyword.
    pub fn as_str(self) -> &'static str {
        match self {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary => "binary",
            PcdEncoding::BinaryCompressed => "binary_compressed",
        }
    }
}

/// A parsed PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// VERSION, when given.
    pub version: Option<String>,
    /// Declared fields, in file order.
    pub fields: Vec<PcdField>,
    /// WIDTH.
    pub width: usize,
    /// HEIGHT.
    pub height: usize,
    /// VIEWPOINT `tx ty tz qw qx qy qz`.
    pub viewpoint: [f64; 7],
    /// POINTS (number of points in the data).
    pub points: usize,
    /// DATA.
    pub encoding: PcdEncoding,
}

impl PcdHeader {
    /// Bytes of one binary record: sum of `size * count`; `None` when that overflows.
    pub fn record_bytes(&self) -> Option<usize> {
        self.fields.iter().try_fold(0_usize, |sum, f| {
            f.size_bytes
                .checked_mul(f.count)
                .and_then(|b| sum.checked_add(b))
        })
    }

    /// Values of one point: sum of `count`; `None` when that overflows.
    pub fn values_per_point(&self) -> Option<usize> {
        self.fields
            .iter()
            .try_fold(0_usize, |sum, f| sum.checked_add(f.count))
    }
}

/// A decoded PCD file.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdCloud {
    /// The header as declared.
    pub header: PcdHeader,
    /// The points (finite ones), with intensity/ring/time channels when the file has them.
    pub cloud: Cloud,
    /// Every other scalar (COUNT 1) field, one value per kept point, by name.
    pub extra: BTreeMap<String, Vec<f64>>,
    /// Points dropped because a coordinate was not finite.
    pub dropped_non_finite: usize,
}

/// A PCD file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum PcdError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A header line is malformed.
    #[error("PCD header line {line}: {msg}")]
    Header {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A required header key is absent.
    #[error("PCD header has no {key} line")]
    MissingKey {
        /// FIELDS, TYPE, SIZE, WIDTH or DATA.
        key: &'static str,
    },
    /// x, y or z is not a field.
    #[error("PCD has no `{name}` field")]
    MissingField {
        /// `x`, `y` or `z`.
        name: &'static str,
    },
    /// A SIZE that the field's TYPE cannot have in binary data.
    #[error(
        "PCD header line {line}: field `{field}` has SIZE {size} which TYPE {kind:?} cannot have"
    )]
    BadSize {
        /// 1-based line number of SIZE.
        line: usize,
        /// Field name.
        field: String,
        /// Declared SIZE.
        size: usize,
        /// Declared TYPE.
        kind: PcdType,
    },
    /// An ascii data line is malformed.
    #[error("PCD data line {line}: {msg}")]
    Data {
        /// 1-based line number in the file.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The binary data length disagrees with POINTS and the declared sizes.
    #[error("PCD {encoding} data is {actual} bytes, header implies {expected}")]
    DataLength {
        /// DATA keyword.
        encoding: &'static str,
        /// Bytes implied by POINTS x record size.
        expected: usize,
        /// Bytes present.
        actual: usize,
    },
    /// The compressed block is malformed.
    #[error("PCD binary_compressed block: {0}")]
    Lzf(#[from] LzfError),
    /// WIDTH x HEIGHT (the point count when POINTS is absent) overflows.
    #[error("PCD header: WIDTH {width} x HEIGHT {height} overflows")]
    PointCountOverflow {
        /// WIDTH.
        width: usize,
        /// HEIGHT.
        height: usize,
    },
    /// A field's SIZE x COUNT, or one point's total (bytes or values), overflows.
    #[error(
        "PCD header: field `{field}` with SIZE {size} x COUNT {count} overflows one point's record"
    )]
    RecordOverflow {
        /// The field at which the size overflowed.
        field: String,
        /// Its SIZE.
        size: usize,
        /// Its COUNT.
        count: usize,
    },
    /// One field of one point needs more bytes than the whole data holds.
    #[error(
        "PCD header: field `{field}` (SIZE {size} x COUNT {count}) needs more than the {available} bytes of {encoding} data for one point"
    )]
    FieldExceedsData {
        /// Field name.
        field: String,
        /// Its SIZE.
        size: usize,
        /// Its COUNT.
        count: usize,
        /// Bytes of data present (uncompressed size for `binary_compressed`).
        available: usize,
        /// DATA keyword.
        encoding: &'static str,
    },
    /// POINTS x record bytes overflows.
    #[error("PCD header: POINTS {points} x {record_bytes}-byte record overflows")]
    DataSizeOverflow {
        /// POINTS.
        points: usize,
        /// Bytes per point.
        record_bytes: usize,
    },
    /// The ascii data is too short to hold POINTS points of the declared values, even at one
    /// byte per value.
    #[error(
        "PCD ascii data is {actual} bytes, too short for POINTS {points} of {values_per_point} values each"
    )]
    AsciiTooShort {
        /// POINTS.
        points: usize,
        /// Values per point (sum of COUNT).
        values_per_point: usize,
        /// Bytes present.
        actual: usize,
    },
    /// The `binary_compressed` sizes are impossible for LZF.
    #[error(
        "PCD binary_compressed header: {uncompressed} uncompressed bytes cannot come from {compressed} compressed bytes (LZF expands at most {max_expansion}x)"
    )]
    CompressedSizeImpossible {
        /// Declared compressed size.
        compressed: usize,
        /// Declared uncompressed size.
        uncompressed: usize,
        /// [`lzf::MAX_EXPANSION`].
        max_expansion: usize,
    },
}

/// Reads and decodes a PCD file.
pub fn read_pcd(path: &Path) -> Result<PcdCloud, PcdError> {
    let bytes = std::fs::read(path).map_err(|source| PcdError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_pcd(&bytes)
}

/// Header lines parsed so far, before defaults are applied.
#[derive(Default)]
struct RawHeader {
    version: Option<String>,
    names: Option<(usize, Vec<String>)>,
    sizes: Option<(usize, Vec<usize>)>,
    types: Option<(usize, Vec<PcdType>)>,
    counts: Option<(usize, Vec<usize>)>,
    width: Option<usize>,
    height: Option<usize>,
    viewpoint: Option<[f64; 7]>,
    points: Option<usize>,
}

fn parse_list<T>(
    line: usize,
    key: &str,
    toks: &[&str],
    f: impl Fn(&str) -> Option<T>,
) -> Result<Vec<T>, PcdError> {
    toks.iter()
        .map(|t| {
            f(t).ok_or_else(|| PcdError::Header {
                line,
                msg: format!("{key}: cannot parse `{t}`"),
            })
        })
        .collect()
}

fn parse_one(line: usize, key: &str, toks: &[&str]) -> Result<usize, PcdError> {
    match toks {
        [t] => t.parse().map_err(|_| PcdError::Header {
            line,
            msg: format!("{key}: cannot parse `{t}`"),
        }),
        _ => Err(PcdError::Header {
            line,
            msg: format!("{key} takes one value, got {}", toks.len()),
        }),
    }
}

/// Parses the header; returns it and the byte offset and line number where the data starts.
fn parse_header(bytes: &[u8]) -> Result<(PcdHeader, usize, usize), PcdError> {
    let mut raw = RawHeader::default();
    let mut pos = 0;
    let mut line_no = 0;
    while pos < bytes.len() {
        line_no += 1;
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| pos + k);
        let text = String::from_utf8_lossy(&bytes[pos..end]);
        pos = (end + 1).min(bytes.len());
        let text = text.split('#').next().unwrap_or("").trim();
        let toks: Vec<&str> = text.split_whitespace().collect();
        let Some((key, rest)) = toks.split_first() else {
            continue;
        };
        let line = line_no;
        match key.to_ascii_uppercase().as_str() {
            "VERSION" => raw.version = Some(rest.join(" ")),
            "FIELDS" | "COLUMNS" => {
                raw.names = Some((line, rest.iter().map(|s| (*s).to_owned()).collect()))
            }
            "SIZE" => raw.sizes = Some((line, parse_list(line, "SIZE", rest, |t| t.parse().ok())?)),
            "TYPE" => {
                let types = parse_list(line, "TYPE", rest, |t| {
                    match t.to_ascii_uppercase().as_str() {
                        "I" => Some(PcdType::Signed),
                        "U" => Some(PcdType::Unsigned),
                        "F" => Some(PcdType::Float),
                        _ => None,
                    }
                })?;
                raw.types = Some((line, types));
            }
            "COUNT" => {
                raw.counts = Some((line, parse_list(line, "COUNT", rest, |t| t.parse().ok())?))
            }
            "WIDTH" => raw.width = Some(parse_one(line, "WIDTH", rest)?),
            "HEIGHT" => raw.height = Some(parse_one(line, "HEIGHT", rest)?),
            "POINTS" => raw.points = Some(parse_one(line, "POINTS", rest)?),
            "VIEWPOINT" => {
                let v = parse_list(line, "VIEWPOINT", rest, |t| t.parse::<f64>().ok())?;
                let v: [f64; 7] = v.try_into().map_err(|v: Vec<f64>| PcdError::Header {
                    line,
                    msg: format!("VIEWPOINT takes 7 values, got {}", v.len()),
                })?;
                raw.viewpoint = Some(v);
            }
            "DATA" => {
                let encoding = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdEncoding::Ascii,
                    Some("binary") => PcdEncoding::Binary,
                    Some("binary_compressed") => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(PcdError::Header {
                            line,
                            msg: format!("unknown DATA encoding {:?}", other.unwrap_or("")),
                        });
                    }
                };
                let header = finish_header(raw, encoding)?;
                return Ok((header, pos, line_no + 1));
            }
            _ => {} // Unknown keys are tolerated.
        }
    }
    Err(PcdError::MissingKey { key: "DATA" })
}

fn finish_header(raw: RawHeader, encoding: PcdEncoding) -> Result<PcdHeader, PcdError> {
    let (_, names) = raw.names.ok_or(PcdError::MissingKey { key: "FIELDS" })?;
    let (size_line, sizes) = raw.sizes.ok_or(PcdError::MissingKey { key: "SIZE" })?;
    let (type_line, types) = raw.types.ok_or(PcdError::MissingKey { key: "TYPE" })?;
    let n = names.len();
    let check = |line: usize, key: &str, len: usize| {
        if len == n {
            Ok(())
        } else {
            Err(PcdError::Header {
                line,
                msg: format!("{key} has {len} values for {n} FIELDS"),
            })
        }
    };
    check(size_line, "SIZE", sizes.len())?;
    check(type_line, "TYPE", types.len())?;
    let counts = match raw.counts {
        Some((line, c)) => {
            check(line, "COUNT", c.len())?;
            c
        }
        None => vec![1; n],
    };
    let fields: Vec<PcdField> = (0..n)
        .map(|i| PcdField {
            name: names[i].clone(),
            size_bytes: sizes[i],
            kind: types[i],
            count: counts[i],
        })
        .collect();
    if encoding != PcdEncoding::Ascii {
        for f in &fields {
            let ok = match f.kind {
                PcdType::Float => matches!(f.size_bytes, 4 | 8),
                PcdType::Signed | PcdType::Unsigned => matches!(f.size_bytes, 1 | 2 | 4 | 8),
            };
            if !ok {
                return Err(PcdError::BadSize {
                    line: size_line,
                    field: f.name.clone(),
                    size: f.size_bytes,
                    kind: f.kind,
                });
            }
        }
    }
    let height = raw.height.unwrap_or(1);
    let width = match (raw.width, raw.points) {
        (Some(w), _) => w,
        (None, Some(p)) => p,
        (None, None) => return Err(PcdError::MissingKey { key: "WIDTH" }),
    };
    let points = match raw.points {
        Some(p) => p,
        None => width
            .checked_mul(height)
            .ok_or(PcdError::PointCountOverflow { width, height })?,
    };
    let header = PcdHeader {
        version: raw.version,
        fields,
        width,
        height,
        viewpoint: raw.viewpoint.unwrap_or([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        points,
        encoding,
    };
    // Every later index into a row of values relies on this sum fitting.
    if header.values_per_point().is_none() {
        return Err(record_overflow(&header.fields, |sum, f| {
            sum.checked_add(f.count)
        }));
    }
    Ok(header)
}

/// The error naming the first field at which `step` (an accumulation over fields) overflows.
fn record_overflow(
    fields: &[PcdField],
    step: impl Fn(usize, &PcdField) -> Option<usize>,
) -> PcdError {
    let mut sum = 0_usize;
    let culprit = fields.iter().find(|f| match step(sum, f) {
        Some(next) => {
            sum = next;
            false
        }
        None => true,
    });
    let (field, size, count) = culprit.map_or((String::new(), 0, 0), |f| {
        (f.name.clone(), f.size_bytes, f.count)
    });
    PcdError::RecordOverflow { field, size, count }
}

/// Bytes of one binary record, each field checked against the `available` bytes first (a field
/// larger than the whole data names itself rather than making the record overflow).
fn checked_record_bytes(
    fields: &[PcdField],
    available: usize,
    encoding: PcdEncoding,
) -> Result<usize, PcdError> {
    let mut record = 0_usize;
    for f in fields {
        let field_bytes = f.size_bytes.checked_mul(f.count);
        if field_bytes.is_none_or(|b| b > available) {
            return Err(PcdError::FieldExceedsData {
                field: f.name.clone(),
                size: f.size_bytes,
                count: f.count,
                available,
                encoding: encoding.as_str(),
            });
        }
        record = field_bytes
            .and_then(|b| record.checked_add(b))
            .ok_or_else(|| PcdError::RecordOverflow {
                field: f.name.clone(),
                size: f.size_bytes,
                count: f.count,
            })?;
    }
    Ok(record)
}

/// Where each channel comes from: index of the field's first element in the flat value row.
struct ChannelMap {
    xyz: [usize; 3],
    intensity: Option<usize>,
    ring: Option<usize>,
    /// Value index and whether the field is a float (seconds) rather than an integer (ns).
    time: Option<(usize, bool)>,
    /// Name and value index of every other scalar field.
    extra: Vec<(String, usize)>,
}

impl ChannelMap {
    fn new(fields: &[PcdField]) -> Result<Self, PcdError> {
        let mut start = Vec::with_capacity(fields.len());
        let mut k = 0;
        for f in fields {
            start.push(k);
            k += f.count;
        }
        let find = |name: &str| fields.iter().position(|f| f.name == name && f.count >= 1);
        let first = |names: &[&str]| names.iter().find_map(|n| find(n));
        let coord = |name: &'static str| {
            find(name)
                .map(|i| start[i])
                .ok_or(PcdError::MissingField { name })
        };
        let xyz = [coord("x")?, coord("y")?, coord("z")?];
        let intensity = first(&INTENSITY_NAMES);
        let ring = first(&RING_NAMES);
        let time = first(&TIME_NAMES);
        let used = |i: usize| {
            [
                Some(i) == find("x"),
                Some(i) == find("y"),
                Some(i) == find("z"),
            ]
            .contains(&true)
                || Some(i) == intensity
                || Some(i) == ring
                || Some(i) == time
        };
        let extra = (0..fields.len())
            .filter(|&i| fields[i].count == 1 && !used(i))
            .map(|i| (fields[i].name.clone(), start[i]))
            .collect();
        Ok(Self {
            xyz,
            intensity: intensity.map(|i| start[i]),
            ring: ring.map(|i| start[i]),
            time: time.map(|i| (start[i], fields[i].kind == PcdType::Float)),
            extra,
        })
    }
}

/// Accumulates points from rows of flat values.
struct Builder {
    map: ChannelMap,
    cloud: Cloud,
    extra: Vec<Vec<f64>>,
    dropped_non_finite: usize,
}

impl Builder {
    fn new(map: ChannelMap, n: usize) -> Self {
        let cloud = Cloud::with_capacity(
            n,
            map.intensity.is_some(),
            map.ring.is_some(),
            map.time.is_some(),
        );
        let extra = map.extra.iter().map(|_| Vec::with_capacity(n)).collect();
        Self {
            map,
            cloud,
            extra,
            dropped_non_finite: 0,
        }
    }

    /// Adds one point given a getter of its k-th flat value.
    #[inline]
    fn push(&mut self, v: impl Fn(usize) -> f64) {
        let m = &self.map;
        let p = [v(m.xyz[0]) as f32, v(m.xyz[1]) as f32, v(m.xyz[2]) as f32];
        if !p.iter().all(|c| c.is_finite()) {
            self.dropped_non_finite += 1;
            return;
        }
        self.cloud.xyz.push(p);
        if let Some(k) = m.intensity {
            self.cloud.intensity.push(v(k) as f32);
        }
        if let Some(k) = m.ring {
            self.cloud.ring.push(v(k) as u16);
        }
        if let Some((k, float)) = m.time {
            let ns = if float { (v(k) * 1e9).round() } else { v(k) };
            // `as` saturates into 0..=u32::MAX.
            self.cloud.time_offset_ns.push(ns as u32);
        }
        for (j, (_, k)) in m.extra.iter().enumerate() {
            self.extra[j].push(v(*k));
        }
    }

    fn finish(self, header: PcdHeader) -> PcdCloud {
        let extra = self
            .map
            .extra
            .into_iter()
            .map(|(n, _)| n)
            .zip(self.extra)
            .collect();
        PcdCloud {
            header,
            cloud: self.cloud,
            extra,
            dropped_non_finite: self.dropped_non_finite,
        }
    }
}

/// Reads one little-endian element as f64.
#[inline]
fn read_elem(b: &[u8], kind: PcdType) -> f64 {
    fn a<const N: usize>(b: &[u8]) -> [u8; N] {
        let mut x = [0; N];
        x.copy_from_slice(&b[..N]);
        x
    }
    match (kind, b.len()) {
        (PcdType::Float, 4) => f64::from(f32::from_le_bytes(a(b))),
        (PcdType::Float, _) => f64::from_le_bytes(a(b)),
        (PcdType::Signed, 1) => f64::from(b[0] as i8),
        (PcdType::Signed, 2) => f64::from(i16::from_le_bytes(a(b))),
        (PcdType::Signed, 4) => f64::from(i32::from_le_bytes(a(b))),
        (PcdType::Signed, _) => i64::from_le_bytes(a(b)) as f64,
        (PcdType::Unsigned, 1) => f64::from(b[0]),
        (PcdType::Unsigned, 2) => f64::from(u16::from_le_bytes(a(b))),
        (PcdType::Unsigned, 4) => f64::from(u32::from_le_bytes(a(b))),
        (PcdType::Unsigned, _) => u64::from_le_bytes(a(b)) as f64,
    }
}

/// Parses a PCD file held in memory.
///
/// Steps: parse the header; check every size it implies against the data present; only then
/// allocate and decode (ascii line by line, binary record by record, binary_compressed field by
/// field after decompression).
pub fn parse_pcd(bytes: &[u8]) -> Result<PcdCloud, PcdError> {
    let (header, data_start, data_line) = parse_header(bytes)?;
    let map = ChannelMap::new(&header.fields)?;
    let data = bytes.get(data_start..).unwrap_or_default();
    match header.encoding {
        PcdEncoding::Ascii => parse_ascii(header, map, data, data_line),
        PcdEncoding::Binary => parse_binary(header, map, data),
        PcdEncoding::BinaryCompressed => parse_compressed(header, map, data),
    }
}

/// Per flat value of a point: (field index, byte offset of the element within a binary record).
///
/// Called only once the values per point are known to be bounded by the data. Offsets saturate:
/// binary records were checked to fit, and ascii (which does not trust SIZE) never reads them.
fn element_table(fields: &[PcdField]) -> Vec<(usize, usize)> {
    let mut elems = Vec::new();
    let mut off = 0_usize;
    for (i, f) in fields.iter().enumerate() {
        for _ in 0..f.count {
            elems.push((i, off));
            off = off.saturating_add(f.size_bytes);
        }
    }
    elems
}

fn parse_ascii(
    header: PcdHeader,
    map: ChannelMap,
    data: &[u8],
    data_line: usize,
) -> Result<PcdCloud, PcdError> {
    let n = header.points;
    // Checked in `finish_header`.
    let values = header.values_per_point().unwrap_or(usize::MAX);
    // Each value takes at least one byte: bound the row and the point count by the data.
    if n > 0 {
        if let Some(f) = header.fields.iter().find(|f| f.count > data.len()) {
            return Err(PcdError::FieldExceedsData {
                field: f.name.clone(),
                size: f.size_bytes,
                count: f.count,
                available: data.len(),
                encoding: PcdEncoding::Ascii.as_str(),
            });
        }
        if n.checked_mul(values).is_none_or(|b| b > data.len()) {
            return Err(PcdError::AsciiTooShort {
                points: n,
                values_per_point: values,
                actual: data.len(),
            });
        }
    }
    let text = String::from_utf8_lossy(data);
    let mut b = Builder::new(map, n);
    let elems = if n > 0 {
        element_table(&header.fields)
    } else {
        Vec::new()
    };
    let mut row = vec![0.0_f64; elems.len()];
    let mut seen = 0;
    for (k, line) in text.lines().enumerate() {
        let line_no = data_line + k;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if seen == n {
            return Err(PcdError::Data {
                line: line_no,
                msg: format!("more than POINTS = {n} points"),
            });
        }
        let mut toks = line.split_ascii_whitespace();
        for (j, slot) in row.iter_mut().enumerate() {
            let t = toks.next().ok_or_else(|| PcdError::Data {
                line: line_no,
                msg: format!("{} values, expected {}", j, elems.len()),
            })?;
            *slot = t.parse().map_err(|_| PcdError::Data {
                line: line_no,
                msg: format!(
                    "cannot parse `{t}` for field `{}`",
                    header.fields[elems[j].0].name
                ),
            })?;
        }
        if toks.next().is_some() {
            return Err(PcdError::Data {
                line: line_no,
                msg: format!("more than {} values", elems.len()),
            });
        }
        b.push(|j| row[j]);
        seen += 1;
    }
    if seen != n {
        return Err(PcdError::Data {
            line: data_line + text.lines().count(),
            msg: format!("{seen} points, POINTS says {n}"),
        });
    }
    Ok(b.finish(header))
}

/// Bytes of one record of a binary header with `available` bytes of (uncompressed) data: with
/// POINTS 0 the record only has to fit in `usize`, otherwise every field must fit in the data.
fn record_bytes_for(header: &PcdHeader, available: usize) -> Result<usize, PcdError> {
    if header.points == 0 {
        header.record_bytes().ok_or_else(|| {
            record_overflow(&header.fields, |sum, f| {
                f.size_bytes
                    .checked_mul(f.count)
                    .and_then(|b| sum.checked_add(b))
            })
        })
    } else {
        checked_record_bytes(&header.fields, available, header.encoding)
    }
}

/// Bytes of `n` records of `record` bytes, or the error naming both.
fn total_bytes(n: usize, record: usize) -> Result<usize, PcdError> {
    n.checked_mul(record).ok_or(PcdError::DataSizeOverflow {
        points: n,
        record_bytes: record,
    })
}

fn parse_binary(header: PcdHeader, map: ChannelMap, data: &[u8]) -> Result<PcdCloud, PcdError> {
    let n = header.points;
    let record = record_bytes_for(&header, data.len())?;
    let expected = total_bytes(n, record)?;
    if data.len() != expected {
        return Err(PcdError::DataLength {
            encoding: "binary",
            expected,
            actual: data.len(),
        });
    }
    let mut b = Builder::new(map, n);
    if n == 0 {
        return Ok(b.finish(header));
    }
    // n >= 1 and every element is >= 1 byte, so the table is no longer than one record.
    let kinds: Vec<(usize, usize, PcdType)> = element_table(&header.fields)
        .into_iter()
        .map(|(i, o)| (o, header.fields[i].size_bytes, header.fields[i].kind))
        .collect();
    for rec in data.chunks_exact(record.max(1)) {
        b.push(|j| {
            let (o, s, k) = kinds[j];
            read_elem(&rec[o..o + s], k)
        });
    }
    Ok(b.finish(header))
}

fn parse_compressed(header: PcdHeader, map: ChannelMap, data: &[u8]) -> Result<PcdCloud, PcdError> {
    let n = header.points;
    let word = |o: usize| -> Result<usize, PcdError> {
        let w = data.get(o..o + 4).ok_or(PcdError::DataLength {
            encoding: "binary_compressed",
            expected: 8,
            actual: data.len(),
        })?;
        Ok(u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as usize)
    };
    let compressed = word(0)?;
    let uncompressed = word(4)?;
    let block = data
        .get(8..8_usize.saturating_add(compressed))
        .ok_or(PcdError::DataLength {
            encoding: "binary_compressed",
            expected: 8_usize.saturating_add(compressed),
            actual: data.len(),
        })?;
    if uncompressed > compressed.saturating_mul(lzf::MAX_EXPANSION) {
        return Err(PcdError::CompressedSizeImpossible {
            compressed,
            uncompressed,
            max_expansion: lzf::MAX_EXPANSION,
        });
    }
    let record = record_bytes_for(&header, uncompressed)?;
    let expected = total_bytes(n, record)?;
    if uncompressed != expected {
        return Err(PcdError::DataLength {
            encoding: "binary_compressed",
            expected,
            actual: uncompressed,
        });
    }
    let raw = lzf::decompress(block, uncompressed)?;
    let mut b = Builder::new(map, n);
    if n == 0 {
        return Ok(b.finish(header));
    }
    // Structure of arrays: field by field, each `n * size * count` bytes (all within `expected`).
    let mut field_start = Vec::with_capacity(header.fields.len());
    let mut o = 0;
    for f in &header.fields {
        field_start.push(o);
        o += n * f.size_bytes * f.count;
    }
    // n >= 1 and every element is >= 1 byte, so the table is no longer than one record.
    let elem_index: Vec<(usize, usize)> = header
        .fields
        .iter()
        .enumerate()
        .flat_map(|(i, f)| (0..f.count).map(move |c| (i, c)))
        .collect();
    for p in 0..n {
        b.push(|j| {
            let (i, c) = elem_index[j];
            let f = &header.fields[i];
            let s = f.size_bytes;
            let at = field_start[i] + (p * f.count + c) * s;
            read_elem(&raw[at..at + s], f.kind)
        });
    }
    Ok(b.finish(header))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "# .PCD v0.7 - Point Cloud Data file format\n\
        VERSION 0.7\n\
        FIELDS x y z intensity t reflectivity ring ambient range\n\
        SIZE 4 4 4 4 4 2 1 2 4\n\
        TYPE F F F F U U U U U\n\
        COUNT 1 1 1 1 1 1 1 1 1\n\
        WIDTH 3\n\
        HEIGHT 1\n\
        VIEWPOINT 0 0 0 1 0 0 0\n\
        POINTS 3\n\
        DATA ascii\n\
        -1.073641 1.65874 0.0194164 46 14710570 20 0 308 1976\n\
        -1.05342 1.638466 0.01965586 93 14760780 41 63 246 1948\n\
        nan nan nan 0 0 0 0 0 0\n";

    #[test]
    fn ascii_with_tumtraf_ring_size_quirk_parses() {
        let pcd = parse_pcd(ASCII.as_bytes()).expect("parse");
        assert_eq!(pcd.header.points, 3);
        assert_eq!(pcd.header.fields[6].size_bytes, 1);
        assert_eq!(pcd.cloud.len(), 2);
        assert_eq!(pcd.dropped_non_finite, 1);
        assert_eq!(pcd.cloud.xyz[0], [-1.073641, 1.65874, 0.0194164]);
        assert_eq!(pcd.cloud.intensity, vec![46.0, 93.0]);
        assert_eq!(pcd.cloud.ring, vec![0, 63]);
        assert_eq!(pcd.cloud.time_offset_ns, vec![14_710_570, 14_760_780]);
        let names: Vec<&str> = pcd.extra.keys().map(String::as_str).collect();
        assert_eq!(names, vec!["ambient", "range", "reflectivity"]);
        assert_eq!(pcd.extra["range"], vec![1976.0, 1948.0]);
    }

    /// Builds a header for fields `(name, size, type, count)`.
    fn header(fields: &[(&str, usize, char, usize)], n: usize, data: &str) -> Vec<u8> {
        let names: Vec<String> = fields.iter().map(|f| f.0.to_owned()).collect();
        let sizes: Vec<String> = fields.iter().map(|f| f.1.to_string()).collect();
        let types: Vec<String> = fields.iter().map(|f| f.2.to_string()).collect();
        let counts: Vec<String> = fields.iter().map(|f| f.3.to_string()).collect();
        format!(
            "VERSION .7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {data}\n",
            names.join(" "),
            sizes.join(" "),
            types.join(" "),
            counts.join(" ")
        )
        .into_bytes()
    }

    const FIELDS: [(&str, usize, char, usize); 6] = [
        ("x", 4, 'F', 1),
        ("y", 4, 'F', 1),
        ("z", 8, 'F', 1),
        ("pad", 1, 'U', 3),
        ("intensity", 2, 'U', 1),
        ("ring", 1, 'I', 1),
    ];

    /// Points `(x, y, z, intensity, ring)` for the binary tests.
    fn points() -> Vec<(f32, f32, f64, u16, i8)> {
        (0..50)
            .map(|i| {
                (
                    i as f32,
                    -(i as f32) / 4.0,
                    f64::from(i) * 0.5 + 0.25,
                    1000 + i as u16,
                    (i % 32) as i8,
                )
            })
            .collect()
    }

    fn check_points(pcd: &PcdCloud) {
        let pts = points();
        assert_eq!(pcd.cloud.len(), pts.len());
        for (k, p) in pts.iter().enumerate() {
            assert_eq!(pcd.cloud.xyz[k], [p.0, p.1, p.2 as f32]);
            assert_eq!(pcd.cloud.intensity[k], f32::from(p.3));
            assert_eq!(pcd.cloud.ring[k], p.4 as u16);
        }
        assert!(pcd.extra.is_empty(), "count-3 pad is not an extra scalar");
    }

    #[test]
    fn binary_mixed_sizes_and_counts_parse() {
        let mut f = header(&FIELDS, 50, "binary");
        for p in points() {
            f.extend_from_slice(&p.0.to_le_bytes());
            f.extend_from_slice(&p.1.to_le_bytes());
            f.extend_from_slice(&p.2.to_le_bytes());
            f.extend_from_slice(&[7, 7, 7]);
            f.extend_from_slice(&p.3.to_le_bytes());
            f.push(p.4 as u8);
        }
        let pcd = parse_pcd(&f).expect("parse");
        assert_eq!(pcd.header.encoding, PcdEncoding::Binary);
        assert_eq!(pcd.header.record_bytes(), Some(22));
        check_points(&pcd);
    }

    #[test]
    fn binary_compressed_field_major_parses() {
        let pts = points();
        let mut raw = Vec::new();
        pts.iter()
            .for_each(|p| raw.extend_from_slice(&p.0.to_le_bytes()));
        pts.iter()
            .for_each(|p| raw.extend_from_slice(&p.1.to_le_bytes()));
        pts.iter()
            .for_each(|p| raw.extend_from_slice(&p.2.to_le_bytes()));
        pts.iter().for_each(|_| raw.extend_from_slice(&[7, 7, 7]));
        pts.iter()
            .for_each(|p| raw.extend_from_slice(&p.3.to_le_bytes()));
        pts.iter().for_each(|p| raw.push(p.4 as u8));
        let block = lzf::compress(&raw);
        let mut f = header(&FIELDS, 50, "binary_compressed");
        f.extend_from_slice(&(block.len() as u32).to_le_bytes());
        f.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        f.extend_from_slice(&block);
        let pcd = parse_pcd(&f).expect("parse");
        check_points(&pcd);
    }

    #[test]
    fn binary_size_incompatible_with_type_is_an_error_with_line() {
        let f = header(
            &[("x", 4, 'F', 1), ("y", 4, 'F', 1), ("z", 2, 'F', 1)],
            1,
            "binary",
        );
        let e = parse_pcd(&f).expect_err("must fail");
        assert!(
            matches!(e, PcdError::BadSize { line: 3, ref field, size: 2, kind: PcdType::Float } if field == "z"),
            "{e}"
        );
    }

    #[test]
    fn binary_data_shorter_than_declared_sizes_is_an_error() {
        // The TUMTraf quirk in binary form: ring declared 1 byte but written as 2 makes the data too long.
        let mut f = header(
            &[
                ("x", 4, 'F', 1),
                ("y", 4, 'F', 1),
                ("z", 4, 'F', 1),
                ("ring", 1, 'U', 1),
            ],
            2,
            "binary",
        );
        f.extend_from_slice(&[0_u8; 2 * 14]);
        let e = parse_pcd(&f).expect_err("must fail");
        assert!(
            matches!(
                e,
                PcdError::DataLength {
                    expected: 26,
                    actual: 28,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn ascii_wrong_token_count_names_the_line() {
        let text = ASCII.replace(
            "-1.05342 1.638466 0.01965586 93 14760780 41 63 246 1948",
            "1 2 3",
        );
        let e = parse_pcd(text.as_bytes()).expect_err("must fail");
        assert!(matches!(e, PcdError::Data { line: 13, .. }), "{e}");
    }

    #[test]
    fn ascii_bad_number_names_the_line_and_field() {
        let text = ASCII.replace("-1.073641 1.65874", "-1.073641 oops");
        let e = parse_pcd(text.as_bytes()).expect_err("must fail");
        assert!(
            matches!(e, PcdError::Data { line: 12, ref msg } if msg.contains("`y`")),
            "{e}"
        );
    }

    #[test]
    fn ascii_fewer_points_than_declared_is_an_error() {
        let text = ASCII.replace("POINTS 3", "POINTS 4");
        assert!(matches!(
            parse_pcd(text.as_bytes()),
            Err(PcdError::Data { .. })
        ));
    }

    #[test]
    fn header_value_count_mismatch_names_the_line() {
        let text = ASCII.replace("TYPE F F F F U U U U U", "TYPE F F F F U U U U");
        let e = parse_pcd(text.as_bytes()).expect_err("must fail");
        assert!(matches!(e, PcdError::Header { line: 5, .. }), "{e}");
    }

    #[test]
    fn missing_data_line_and_missing_coordinate_are_errors() {
        let text = &ASCII[..ASCII.find("DATA").expect("has DATA")];
        assert!(matches!(
            parse_pcd(text.as_bytes()),
            Err(PcdError::MissingKey { key: "DATA" })
        ));
        let text = ASCII.replace("FIELDS x y z", "FIELDS x y q");
        assert!(matches!(
            parse_pcd(text.as_bytes()),
            Err(PcdError::MissingField { name: "z" })
        ));
    }

    #[test]
    fn tolerates_missing_count_points_and_lowercase_keys() {
        let text =
            "fields x y z\nsize 4 4 4\ntype F F F\nwidth 2\ndata ascii\r\n1 2 3\r\n4 5 6\r\n";
        let pcd = parse_pcd(text.as_bytes()).expect("parse");
        assert_eq!(pcd.cloud.xyz, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert!(pcd.cloud.intensity.is_empty());
    }

    /// A header whose `pad` field has COUNT `count`, then `data`.
    fn huge_count_file(count: &str, points: &str, data: &str, payload: &[u8]) -> Vec<u8> {
        let mut f = format!(
            "VERSION .7\nFIELDS x y z pad\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 {count}\n\
             WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA {data}\n"
        )
        .into_bytes();
        f.extend_from_slice(payload);
        f
    }

    #[test]
    fn huge_count_is_rejected_naming_the_field_before_allocating() {
        // The 166-byte file: COUNT 98 million made the reader build a 786 MB element table.
        for data in ["binary", "ascii"] {
            let f = huge_count_file("98000000", "1", data, &[0; 16]);
            let e = parse_pcd(&f).expect_err("must fail");
            assert!(
                matches!(e, PcdError::FieldExceedsData { ref field, count: 98_000_000, available: 16, .. } if field == "pad"),
                "{data}: {e}"
            );
            assert!(e.to_string().contains("`pad`") && e.to_string().contains("98000000"));
        }
    }

    #[test]
    fn huge_count_with_zero_points_is_an_empty_cloud_without_allocating() {
        for data in ["binary", "ascii"] {
            let pcd = parse_pcd(&huge_count_file("98000000000", "0", data, &[])).expect(data);
            assert!(pcd.cloud.is_empty());
        }
    }

    #[test]
    fn ascii_with_a_size_no_binary_record_could_have_still_parses() {
        // Found by io_fuzz: ascii does not trust SIZE, so a huge one must not overflow anything.
        let text = format!(
            "FIELDS x y z\nSIZE {} 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 3\n",
            usize::MAX - 1
        );
        let pcd = parse_pcd(text.as_bytes()).expect("parse");
        assert_eq!(pcd.cloud.xyz, vec![[1.0, 2.0, 3.0]]);
    }

    #[test]
    fn size_times_count_overflow_is_an_error_naming_the_field() {
        let count = (usize::MAX / 2).to_string();
        let f = huge_count_file(&count, "1", "binary", &[0; 16]);
        assert!(matches!(
            parse_pcd(&f),
            Err(PcdError::FieldExceedsData { ref field, .. }) if field == "pad"
        ));
        // Values per point overflow (ascii does not trust SIZE, but COUNT still adds up).
        let f = huge_count_file(&usize::MAX.to_string(), "0", "ascii", &[]);
        let e = parse_pcd(&f).expect_err("must fail");
        assert!(
            matches!(e, PcdError::RecordOverflow { ref field, count, .. } if field == "pad" && count == usize::MAX),
            "{e}"
        );
    }

    #[test]
    fn width_times_height_overflow_is_an_error_not_zero_points() {
        let text = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4294967296\nHEIGHT 4294967296\nDATA binary\n";
        let e = parse_pcd(text.as_bytes()).expect_err("must fail");
        assert!(
            matches!(
                e,
                PcdError::PointCountOverflow {
                    width: 4_294_967_296,
                    height: 4_294_967_296
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn points_times_record_overflow_is_an_error_naming_both() {
        let mut f = header(
            &[("x", 4, 'F', 1), ("y", 4, 'F', 1), ("z", 4, 'F', 1)],
            usize::MAX / 4,
            "binary",
        );
        f.extend_from_slice(&[0; 12]);
        let e = parse_pcd(&f).expect_err("must fail");
        assert!(
            matches!(e, PcdError::DataSizeOverflow { points, record_bytes: 12 } if points == usize::MAX / 4),
            "{e}"
        );
    }

    #[test]
    fn ascii_points_beyond_what_the_data_can_hold_are_rejected_up_front() {
        let text = ASCII.replace("POINTS 3", "POINTS 1000000000000000");
        let e = parse_pcd(text.as_bytes()).expect_err("must fail");
        assert!(
            matches!(
                e,
                PcdError::AsciiTooShort {
                    points: 1_000_000_000_000_000,
                    values_per_point: 9,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn compressed_size_no_lzf_block_can_reach_is_rejected_before_decompressing() {
        let mut f = header(
            &[("x", 4, 'F', 1), ("y", 4, 'F', 1), ("z", 4, 'F', 1)],
            100_000_000,
            "binary_compressed",
        );
        f.extend_from_slice(&2_u32.to_le_bytes());
        f.extend_from_slice(&1_200_000_000_u32.to_le_bytes());
        f.extend_from_slice(&[0x00, 0x00]);
        let e = parse_pcd(&f).expect_err("must fail");
        assert!(
            matches!(
                e,
                PcdError::CompressedSizeImpossible {
                    compressed: 2,
                    uncompressed: 1_200_000_000,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn all_non_finite_cloud_is_empty_with_every_point_counted() {
        let mut f = header(
            &[("x", 4, 'F', 1), ("y", 4, 'F', 1), ("z", 4, 'F', 1)],
            4,
            "binary",
        );
        for _ in 0..4 {
            for v in [f32::NAN, 1.0, f32::INFINITY] {
                f.extend_from_slice(&v.to_le_bytes());
            }
        }
        let pcd = parse_pcd(&f).expect("parse");
        assert!(pcd.cloud.is_empty());
        assert_eq!((pcd.header.points, pcd.dropped_non_finite), (4, 4));
    }

    #[test]
    fn corrupt_compressed_block_is_an_lzf_error() {
        let mut f = header(
            &[("x", 4, 'F', 1), ("y", 4, 'F', 1), ("z", 4, 'F', 1)],
            1,
            "binary_compressed",
        );
        f.extend_from_slice(&2_u32.to_le_bytes());
        f.extend_from_slice(&12_u32.to_le_bytes());
        f.extend_from_slice(&[0x20, 0x05]);
        assert!(matches!(
            parse_pcd(&f),
            Err(PcdError::Lzf(LzfError::BadBackReference { .. }))
        ));
    }
}
