//! Training-dataset exports of labeled frames (issue 18): the layouts detector frameworks load.
//!
//! - [`frames`]: per-frame datasets, OpenPCDet's custom layout (`points/*.npy`, `labels/*.txt`,
//!   `ImageSets/`) and the KITTI object layout (`velodyne/`, `label_2/`, `calib/`, conventions in
//!   [`kitti`]).
//! - [`openlabel`]: ASAM OpenLABEL 1.0, one document per sequence, one object per track.
//! - [`nuscenes_tracking`]: nuScenes tracking results (`tracking_id`, `tracking_name`,
//!   `tracking_score`).
//!
//! Every file is written atomically (a temporary name in the same folder, then a rename), so a
//! crash or Ctrl-C leaves whole files only; a re-run into the same folder replaces what it wrote
//! before and never duplicates a frame.

pub mod frames;
pub mod kitti;
pub mod nuscenes_tracking;
pub mod openlabel;

use std::io::Write as _;
use std::path::Path;

/// Writes `bytes` to `path` atomically: `path` + `.tmp`, synced, then renamed over `path`. On
/// failure the temporary file is removed and `path` keeps what it held.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp_name = path.as_os_str().to_owned();
    tmp_name.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp_name);
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            f.sync_data()
        })
        .and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A NumPy `.npy` (format 1.0) file of a C-order little-endian float32 array of shape
/// `(rows, cols)`: `data` holds `rows * cols` values, row after row.
///
/// Written here rather than with a crate: only this one fixed header is ever written, and the
/// NumPy crates (npyz) pull a Python-literal parser for reading headers that an exporter never
/// needs. The header is the magic string, version 1.0, a little-endian u16 length and the dict
/// literal, padded with spaces and a newline so the data starts at a multiple of 64 bytes.
pub fn npy_f32(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    assert_eq!(rows * cols, data.len(), "npy_f32: data is not rows x cols");
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // magic (6) + version (2) + header length (2) + dict + padding + '\n'
    let unpadded = 10 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(10 + header_len + 4 * data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(
        &u16::try_from(header_len)
            .expect("npy header fits u16")
            .to_le_bytes(),
    );
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Stable 64-bit FNV-1a hash (splits must not change between runs, platforms or Rust versions).
pub(crate) fn fnv1a(seed: u64, text: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in seed.to_le_bytes().iter().chain(text.as_bytes()) {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_names_shape_and_dtype() {
        let data = [1.0_f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let b = npy_f32(2, 4, &data);
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hl = usize::from(u16::from_le_bytes([b[8], b[9]]));
        assert_eq!((10 + hl) % 64, 0, "data starts on a 64-byte boundary");
        let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 4), }"));
        assert!(header.ends_with('\n'));
        assert_eq!(b.len(), 10 + hl + 32);
        assert_eq!(&b[10 + hl..10 + hl + 4], &1.0_f32.to_le_bytes());
        assert_eq!(&b[b.len() - 4..], &8.0_f32.to_le_bytes());
    }

    #[test]
    fn an_empty_array_is_still_two_dimensional() {
        let b = npy_f32(0, 4, &[]);
        let hl = usize::from(u16::from_le_bytes([b[8], b[9]]));
        assert!(
            std::str::from_utf8(&b[10..10 + hl])
                .unwrap()
                .contains("'shape': (0, 4)")
        );
        assert_eq!(b.len(), 10 + hl);
    }

    #[test]
    fn atomic_writes_leave_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
