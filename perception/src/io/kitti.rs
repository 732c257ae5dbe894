//! KITTI Velodyne `.bin` reader: little-endian float32 records of `columns` values per point.
//!
//! `columns = 4` is KITTI's `[x, y, z, reflectance]`; `columns = 5` the nuScenes `.pcd.bin`
//! `[x, y, z, intensity, ring]`. Column 3 (when present) becomes intensity, column 4 ring; further
//! columns are ignored. The file holds exactly `file size / (4 * columns)` records; records with a
//! non-finite coordinate are dropped and counted ([`KittiCloud::dropped_non_finite`]), so bad
//! points never reach the algorithms and never go unreported.
//!
//! `columns` comes from the user (`rsu inspect --columns`), so it is checked before any arithmetic:
//! fewer than 3, a record size that overflows, or a record larger than a non-empty file is a
//! [`KittiError`] naming the value.

use std::path::{Path, PathBuf};

use crate::cloud::Cloud;

/// Bytes of one float32 column.
const COLUMN_BYTES: usize = 4;

/// A decoded `.bin` file.
#[derive(Debug, Clone, PartialEq)]
pub struct KittiCloud {
    /// The points with finite coordinates, with intensity (4+ columns) and ring (5+ columns).
    pub cloud: Cloud,
    /// Records in the file (`file size / record bytes`).
    pub records: usize,
    /// Records dropped because x, y or z was NaN or infinite.
    pub dropped_non_finite: usize,
}

/// A `.bin` file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum KittiError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Fewer than 3 columns requested.
    #[error("a point needs at least 3 columns (x, y, z), got {columns}")]
    TooFewColumns {
        /// Requested columns.
        columns: usize,
    },
    /// `4 * columns` does not fit in `usize`.
    #[error("columns {columns}: a record of {columns} float32 values overflows")]
    ColumnsOverflow {
        /// Requested columns.
        columns: usize,
    },
    /// One record is larger than the whole (non-empty) file.
    #[error("columns {columns}: one {record_bytes}-byte record is larger than the {len}-byte data")]
    ColumnsExceedData {
        /// Requested columns.
        columns: usize,
        /// Bytes per record.
        record_bytes: usize,
        /// Data length in bytes.
        len: usize,
    },
    /// The byte length is not a whole number of records.
    #[error(
        "{len} bytes is not a multiple of the {record_bytes}-byte record ({columns} float32 columns)"
    )]
    PartialRecord {
        /// File length in bytes.
        len: usize,
        /// Bytes per record.
        record_bytes: usize,
        /// Columns per record.
        columns: usize,
    },
}

/// Reads a `.bin` file of `columns` float32 values per point.
pub fn read_kitti(path: &Path, columns: usize) -> Result<KittiCloud, KittiError> {
    let bytes = std::fs::read(path).map_err(|source| KittiError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_kitti(&bytes, columns)
}

/// [`read_kitti`] without the counts: the cloud of finite points.
pub fn read_kitti_bin(path: &Path, columns: usize) -> Result<Cloud, KittiError> {
    read_kitti(path, columns).map(|k| k.cloud)
}

/// [`parse_kitti`] without the counts: the cloud of finite points.
pub fn parse_kitti_bin(bytes: &[u8], columns: usize) -> Result<Cloud, KittiError> {
    parse_kitti(bytes, columns).map(|k| k.cloud)
}

/// Bytes per record for `columns`, checked against the data length before anything is allocated.
fn record_bytes(columns: usize, len: usize) -> Result<usize, KittiError> {
    if columns < 3 {
        return Err(KittiError::TooFewColumns { columns });
    }
    let record_bytes = columns
        .checked_mul(COLUMN_BYTES)
        .ok_or(KittiError::ColumnsOverflow { columns })?;
    if len > 0 && record_bytes > len {
        return Err(KittiError::ColumnsExceedData {
            columns,
            record_bytes,
            len,
        });
    }
    if !len.is_multiple_of(record_bytes) {
        return Err(KittiError::PartialRecord {
            len,
            record_bytes,
            columns,
        });
    }
    Ok(record_bytes)
}

/// Parses `.bin` bytes of `columns` float32 values per point.
pub fn parse_kitti(bytes: &[u8], columns: usize) -> Result<KittiCloud, KittiError> {
    let record_bytes = record_bytes(columns, bytes.len())?;
    let records = bytes.len() / record_bytes;
    let mut cloud = Cloud::with_capacity(records, columns > 3, columns > 4, false);
    let f = |rec: &[u8], k: usize| {
        let o = COLUMN_BYTES * k;
        f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])
    };
    let mut dropped_non_finite = 0;
    for rec in bytes.chunks_exact(record_bytes) {
        let p = [f(rec, 0), f(rec, 1), f(rec, 2)];
        if !p.iter().all(|c| c.is_finite()) {
            dropped_non_finite += 1;
            continue;
        }
        cloud.xyz.push(p);
        if columns > 3 {
            cloud.intensity.push(f(rec, 3));
        }
        if columns > 4 {
            // nuScenes stores the ring index as a float.
            cloud.ring.push(f(rec, 4) as u16);
        }
    }
    Ok(KittiCloud {
        cloud,
        records,
        dropped_non_finite,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(values: &[f32]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn four_columns_give_xyz_and_reflectance() {
        let c = parse_kitti_bin(&bytes(&[1.0, 2.0, 3.0, 0.5, -4.0, 5.0, -6.0, 0.25]), 4)
            .expect("parse");
        assert_eq!(c.xyz, vec![[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]]);
        assert_eq!(c.intensity, vec![0.5, 0.25]);
        assert!(c.ring.is_empty());
    }

    #[test]
    fn five_columns_give_nuscenes_ring() {
        let c = parse_kitti_bin(&bytes(&[1.0, 2.0, 3.0, 17.0, 31.0]), 5).expect("parse");
        assert_eq!(c.intensity, vec![17.0]);
        assert_eq!(c.ring, vec![31]);
    }

    #[test]
    fn partial_record_is_an_error() {
        let e = parse_kitti_bin(&bytes(&[1.0, 2.0, 3.0, 4.0, 5.0]), 4).expect_err("must fail");
        assert!(
            matches!(
                e,
                KittiError::PartialRecord {
                    len: 20,
                    record_bytes: 16,
                    columns: 4
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn fewer_than_three_columns_is_an_error() {
        assert!(matches!(
            parse_kitti_bin(&[], 2),
            Err(KittiError::TooFewColumns { columns: 2 })
        ));
    }

    #[test]
    fn zero_columns_is_an_error_not_a_division_by_zero() {
        for len in [0, 16] {
            let e = parse_kitti(&vec![0; len], 0).expect_err("must fail");
            assert!(matches!(e, KittiError::TooFewColumns { columns: 0 }), "{e}");
        }
    }

    #[test]
    fn columns_whose_record_overflows_are_an_error_naming_the_value() {
        // 4 * (usize::MAX / 4 + 1) wraps to 0 unchecked; 2^62 + 1 wraps to a 4-byte record.
        for columns in [usize::MAX, usize::MAX / 4 + 1, usize::MAX / 4 + 2] {
            for len in [0, 16] {
                let e = parse_kitti(&vec![0; len], columns).expect_err("must fail");
                assert!(
                    matches!(e, KittiError::ColumnsOverflow { columns: c } if c == columns),
                    "{e}"
                );
                assert!(e.to_string().contains(&columns.to_string()), "{e}");
            }
        }
    }

    #[test]
    fn columns_larger_than_the_data_are_an_error_naming_the_value() {
        let e = parse_kitti(&bytes(&[1.0, 2.0, 3.0, 4.0]), 1 << 40).expect_err("must fail");
        assert!(
            matches!(
                e,
                KittiError::ColumnsExceedData {
                    columns: 0x100_0000_0000,
                    len: 16,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("columns 1099511627776"), "{e}");
    }

    #[test]
    fn empty_file_has_no_points_for_any_sane_column_count() {
        let k = parse_kitti(&[], 1 << 20).expect("parse");
        assert_eq!((k.records, k.cloud.len(), k.dropped_non_finite), (0, 0, 0));
    }

    #[test]
    fn non_finite_points_are_dropped_and_counted() {
        let nan = f32::NAN;
        let inf = f32::INFINITY;
        let k = parse_kitti(
            &bytes(&[nan, 0.0, 0.0, 1.0, 1.0, 2.0, 3.0, 0.5, 0.0, -inf, 0.0, 2.0]),
            4,
        )
        .expect("parse");
        assert_eq!((k.records, k.dropped_non_finite), (3, 2));
        assert_eq!(k.cloud.xyz, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(k.cloud.intensity, vec![0.5]);
    }

    #[test]
    fn all_non_finite_cloud_is_empty_with_every_record_counted() {
        let k = parse_kitti(&bytes(&[f32::NAN; 8]), 4).expect("parse");
        assert_eq!((k.records, k.dropped_non_finite), (2, 2));
        assert!(k.cloud.is_empty() && k.cloud.intensity.is_empty());
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let e = read_kitti_bin(Path::new("/nonexistent/x.bin"), 4).expect_err("must fail");
        assert!(e.to_string().contains("/nonexistent/x.bin"));
    }
}
