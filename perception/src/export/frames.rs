//! Per-frame training datasets: OpenPCDet's custom dataset and the KITTI object layout, written by
//! one streamed exporter ([`FrameExport`]) that differs only in the [`Layout`]'s files.
//!
//! ```text
//! DIR/openpcdet/                         DIR/kitti/
//!   points/<id>.npy                        velodyne/<id>.bin   float32 x y z intensity, no header
//!   labels/<id>.txt                        label_2/<id>.txt    KITTI label lines (see super::kitti)
//!                                          calib/<id>.txt      the camera-free calibration
//!   ImageSets/train.txt, val.txt           ImageSets/train.txt, val.txt
//!   manifest.json                          manifest.json
//! ```
//!
//! OpenPCDet's custom layout (`pcdet/datasets/custom/custom_dataset.py`, the version that reads
//! `points/` and `labels/`), loadable by its `CustomDataset` without edits: `points/<id>.npy`
//! float32 (N, 4) x, y, z, intensity (site frame, metres); `labels/<id>.txt` one box per line
//! `x y z dx dy dz heading_angle category_name`, split on single spaces, seven floats then the
//! class name; (x, y, z) is the box centre, dx the length along the heading, dy the width, dz the
//! height; the heading is counter-clockwise about +z from +x (our yaw). Intensity is the sensor's
//! value, 0 for a sensor whose clouds have no intensity field.
//!
//! Both layouts: the id is `<sequence>_<frame index, 6 digits>` and names every file of a frame.
//! A frame without boxes keeps its points (and label file, empty) but is left out of `ImageSets`:
//! OpenPCDet's info generation fails on an empty label file, for the custom and the KITTI
//! dataset alike.
//!
//! A sequence is one bag, named after its file or folder (with a hash of its path appended when
//! another bag of the same name is already in the folder). Every run into the same folder replaces
//! its own sequence (same ids, files replaced atomically, ids it no longer has removed) and
//! rewrites both splits from every sequence in the manifest: sequences are ordered by a hash of
//! (seed, name) and the first `round(n * val_fraction)` (at least one and not all when there are
//! two or more) go to `val.txt`; a lone sequence goes to `train.txt` whole.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{fnv1a, kitti, npy_f32, write_atomic};
use crate::labels::DetectionFile;

/// The point features of every points file, in column order (OpenPCDet's
/// `POINT_FEATURE_ENCODING.src_feature_list`).
pub const POINT_FEATURES: [&str; 4] = ["x", "y", "z", "intensity"];

/// Which dataset layout a [`FrameExport`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// OpenPCDet's custom dataset.
    OpenPcdet,
    /// The KITTI object layout, camera-free (see [`super::kitti`]).
    Kitti,
}

impl Layout {
    /// The `--format` name, also the export's folder name under `DIR/`.
    pub fn name(self) -> &'static str {
        match self {
            Layout::OpenPcdet => "openpcdet",
            Layout::Kitti => "kitti",
        }
    }

    /// The manifest's `format`.
    fn format(self) -> &'static str {
        match self {
            Layout::OpenPcdet => "openpcdet_custom",
            Layout::Kitti => "kitti_object",
        }
    }

    /// Every per-frame folder with the extension of its files: the points first, the labels
    /// second, then any other (KITTI's calib).
    fn frame_dirs(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Layout::OpenPcdet => &[("points", "npy"), ("labels", "txt")],
            Layout::Kitti => &[("velodyne", "bin"), ("label_2", "txt"), ("calib", "txt")],
        }
    }

    /// The label file of one frame's boxes.
    fn label_text(self, boxes: &[crate::labels::DetectionBox]) -> String {
        let mut text = String::new();
        for b in boxes {
            match self {
                Layout::OpenPcdet => {
                    let [w, l, h] = b.size;
                    let [x, y, z] = b.translation;
                    text.push_str(&format!(
                        "{x:.4} {y:.4} {z:.4} {l:.4} {w:.4} {h:.4} {:.6} {}\n",
                        b.yaw(),
                        class_name(&b.detection_name)
                    ));
                }
                Layout::Kitti => {
                    text.push_str(&kitti::label_line(b));
                    text.push('\n');
                }
            }
        }
        text
    }

    /// The class name a box gets in this layout.
    fn class_of(self, detection_name: &str) -> String {
        match self {
            Layout::OpenPcdet => class_name(detection_name),
            Layout::Kitti => kitti::class_name(detection_name),
        }
    }
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The manifest of an earlier export is not ours or is damaged.
    #[error("{path}: not a manifest of this exporter ({message}); export into an empty folder")]
    Manifest {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// One sequence's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceEntry {
    /// The bag it came from.
    pub bag: String,
    /// Every frame written, by id, with its stamp (nanoseconds).
    pub frames: BTreeMap<String, i64>,
    /// The ids with at least one box (the ones listed in `ImageSets`).
    pub labeled: Vec<String>,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always `openpcdet_custom`.
    pub format: String,
    /// Version of the exporter (the project's).
    pub version: String,
    /// Column names of `points/*.npy`.
    pub point_features: Vec<String>,
    /// Class names that occur in `labels/` (for OpenPCDet's `CLASS_NAMES`).
    pub class_names: Vec<String>,
    /// Seed and validation fraction of the split.
    pub split_seed: u64,
    /// Fraction of sequences in `val.txt`.
    pub val_fraction: f64,
    /// Per sequence: what it holds. Method and parameters of each run go in `runs`.
    pub sequences: BTreeMap<String, SequenceEntry>,
    /// Per sequence: how its labels were made (method, parameters, fixed frame), free-form.
    pub runs: BTreeMap<String, serde_json::Value>,
}

/// What one export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Frames with points written for this sequence.
    pub frames: usize,
    /// Frames with at least one box (listed in `ImageSets`).
    pub labeled_frames: usize,
    /// Boxes written.
    pub boxes: usize,
    /// Ids in `train.txt` / `val.txt` over all sequences.
    pub train: usize,
    /// See `train`.
    pub val: usize,
}

/// An export of one sequence into `root` (`DIR/openpcdet` or `DIR/kitti`), streamed: points as
/// frames pass, labels once they are final ([`Self::finish`]).
#[derive(Debug)]
pub struct FrameExport {
    layout: Layout,
    root: PathBuf,
    sequence: String,
    bag: String,
    frames: BTreeMap<String, i64>,
}

/// A sequence name from a bag path: its last component with anything but `[A-Za-z0-9_-]` as `_`.
pub fn sequence_name(bag: &Path) -> String {
    let base = bag
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let base = base
        .strip_suffix(".mcap")
        .or_else(|| base.strip_suffix(".db3"))
        .unwrap_or(&base);
    let name: String = base
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() { "bag".into() } else { name }
}

impl FrameExport {
    /// Starts (or resumes) an export of sequence `sequence` from `bag` into `root` in `layout`.
    pub fn create(
        layout: Layout,
        root: &Path,
        sequence: &str,
        bag: &str,
    ) -> Result<Self, ExportError> {
        let dirs = layout.frame_dirs().iter().map(|(d, _)| *d);
        for sub in dirs.chain(["ImageSets"]) {
            let d = root.join(sub);
            std::fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        // Refuse a damaged or foreign manifest now, before hours of labeling.
        let manifest = read_manifest(root, layout)?;
        // Another bag already exported under this name (every `rsu simulate` bag is `DIR/bag`):
        // this one gets the name with a hash of its path, so neither replaces the other.
        let taken = manifest
            .as_ref()
            .and_then(|m| m.sequences.get(sequence))
            .is_some_and(|e| e.bag != bag);
        let sequence = if taken {
            format!("{sequence}-{:08x}", fnv1a(0, bag) as u32)
        } else {
            sequence.to_owned()
        };
        Ok(Self {
            layout,
            root: root.to_owned(),
            sequence,
            bag: bag.to_owned(),
            frames: BTreeMap::new(),
        })
    }

    /// The sequence's name (the prefix of its ids).
    pub fn sequence(&self) -> &str {
        &self.sequence
    }

    /// The id of frame `index` of this sequence.
    pub fn frame_id(&self, index: usize) -> String {
        format!("{}_{index:06}", self.sequence)
    }

    /// The layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Writes frame `index`'s points (`[x, y, z, intensity]` rows, site frame), and for KITTI
    /// its calibration file.
    pub fn write_points(
        &mut self,
        index: usize,
        stamp_ns: i64,
        points: &[[f32; 4]],
    ) -> Result<(), ExportError> {
        let id = self.frame_id(index);
        let (points_dir, ext) = self.layout.frame_dirs()[0];
        let path = self.root.join(points_dir).join(format!("{id}.{ext}"));
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let bytes = match self.layout {
            Layout::OpenPcdet => npy_f32(points.len(), 4, &flat),
            Layout::Kitti => flat.iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        write_atomic(&path, &bytes).map_err(io_err(&path))?;
        if self.layout == Layout::Kitti {
            let path = self.root.join("calib").join(format!("{id}.txt"));
            write_atomic(&path, kitti::CALIB.as_bytes()).map_err(io_err(&path))?;
        }
        self.frames.insert(id, stamp_ns);
        Ok(())
    }

    /// Writes every frame's labels from `labels` (by stamp), removes files of ids this sequence
    /// no longer has, updates the manifest and rewrites both splits.
    pub fn finish(
        self,
        labels: &DetectionFile,
        run: serde_json::Value,
        split_seed: u64,
        val_fraction: f64,
    ) -> Result<ExportSummary, ExportError> {
        let mut manifest = read_manifest(&self.root, self.layout)?.unwrap_or_else(|| Manifest {
            format: self.layout.format().into(),
            version: env!("CARGO_PKG_VERSION").into(),
            point_features: POINT_FEATURES.iter().map(|s| (*s).to_owned()).collect(),
            class_names: Vec::new(),
            split_seed,
            val_fraction,
            sequences: BTreeMap::new(),
            runs: BTreeMap::new(),
        });
        manifest.version = env!("CARGO_PKG_VERSION").into();
        manifest.split_seed = split_seed;
        manifest.val_fraction = val_fraction;
        let mut labeled = Vec::new();
        let mut boxes = 0;
        let mut classes: std::collections::BTreeSet<String> =
            manifest.class_names.iter().cloned().collect();
        for (id, &stamp_ns) in &self.frames {
            let frame_boxes = labels
                .results
                .get(&DetectionFile::token(stamp_ns))
                .map(Vec::as_slice)
                .unwrap_or_default();
            let text = self.layout.label_text(frame_boxes);
            classes.extend(
                frame_boxes
                    .iter()
                    .map(|b| self.layout.class_of(&b.detection_name)),
            );
            let (labels_dir, _) = self.layout.frame_dirs()[1];
            let path = self.root.join(labels_dir).join(format!("{id}.txt"));
            write_atomic(&path, text.as_bytes()).map_err(io_err(&path))?;
            if !frame_boxes.is_empty() {
                labeled.push(id.clone());
                boxes += frame_boxes.len();
            }
        }
        // Ids an earlier run of this sequence wrote and this one did not.
        if let Some(old) = manifest.sequences.get(&self.sequence) {
            for id in old
                .frames
                .keys()
                .filter(|id| !self.frames.contains_key(*id))
            {
                for (sub, ext) in self.layout.frame_dirs() {
                    let p = self.root.join(sub).join(format!("{id}.{ext}"));
                    match std::fs::remove_file(&p) {
                        Ok(()) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                        Err(e) => return Err(io_err(&p)(e)),
                    }
                }
            }
        }
        let summary_frames = self.frames.len();
        let labeled_frames = labeled.len();
        manifest.sequences.insert(
            self.sequence.clone(),
            SequenceEntry {
                bag: self.bag.clone(),
                frames: self.frames,
                labeled,
            },
        );
        manifest.runs.insert(self.sequence.clone(), run);
        manifest.class_names = classes.into_iter().collect();
        let (train, val) = split(&manifest);
        for (name, ids) in [("train.txt", &train), ("val.txt", &val)] {
            let path = self.root.join("ImageSets").join(name);
            let text: String = ids.iter().map(|id| format!("{id}\n")).collect();
            write_atomic(&path, text.as_bytes()).map_err(io_err(&path))?;
        }
        let path = self.root.join(MANIFEST);
        let text = serde_json::to_string_pretty(&manifest).expect("the manifest serialises");
        write_atomic(&path, text.as_bytes()).map_err(io_err(&path))?;
        Ok(ExportSummary {
            frames: summary_frames,
            labeled_frames,
            boxes,
            train: train.len(),
            val: val.len(),
        })
    }
}

const MANIFEST: &str = "manifest.json";

/// OpenPCDet's class name of one of our detection names: `car` (every wheeled vehicle) becomes
/// `Vehicle`, as OpenPCDet's custom-dataset tutorial names it; other names keep their spelling
/// with the first letter upper-case. A name never holds a space (the loader splits on spaces).
pub fn class_name(detection_name: &str) -> String {
    if detection_name == crate::labels::VEHICLE {
        return "Vehicle".into();
    }
    let cleaned: String = detection_name
        .chars()
        .map(|c| if c.is_whitespace() { '_' } else { c })
        .collect();
    let mut chars = cleaned.chars();
    match chars.next() {
        Some(c) => c.to_uppercase().chain(chars).collect(),
        None => "Unknown".into(),
    }
}

fn read_manifest(root: &Path, layout: Layout) -> Result<Option<Manifest>, ExportError> {
    let path = root.join(MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path)(e)),
    };
    let bad = |message: String| ExportError::Manifest {
        path: path.display().to_string(),
        message,
    };
    let m: Manifest = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if m.format != layout.format() {
        return Err(bad(format!("format is {:?}", m.format)));
    }
    Ok(Some(m))
}

/// The ids of `train.txt` and `val.txt`: whole sequences, ordered by a seeded hash of their name.
fn split(m: &Manifest) -> (Vec<String>, Vec<String>) {
    let mut names: Vec<&String> = m.sequences.keys().collect();
    names.sort_by_key(|n| (fnv1a(m.split_seed, n), (*n).clone()));
    let n = names.len();
    let mut n_val = (n as f64 * m.val_fraction.clamp(0.0, 1.0)).round() as usize;
    if n < 2 {
        n_val = 0; // one sequence trains; there is nothing to hold out whole
    } else if m.val_fraction > 0.0 {
        n_val = n_val.clamp(1, n - 1);
    }
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for (k, name) in names.iter().enumerate() {
        let ids = m.sequences[*name].labeled.iter().cloned();
        if k < n_val {
            val.extend(ids);
        } else {
            train.extend(ids);
        }
    }
    train.sort();
    val.sort();
    (train, val)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::labels::DetectionBox;

    fn labels_for(stamps: &[(i64, usize)]) -> DetectionFile {
        let mut f: DetectionFile = serde_json::from_str(r#"{"meta": {}, "results": {}}"#).unwrap();
        for &(stamp, n) in stamps {
            let token = DetectionFile::token(stamp);
            let boxes = (0..n)
                .map(|k| DetectionBox {
                    sample_token: token.clone(),
                    translation: [10.0 + k as f64, -2.0, 0.8],
                    size: [1.9, 4.5, 1.6],
                    rotation: DetectionBox::rotation_from_yaw(0.5),
                    velocity: [0.0, 0.0],
                    detection_name: "car".into(),
                    detection_score: 0.9,
                    attribute_name: String::new(),
                    track_id: None,
                    num_pts: None,
                    category: None,
                    heading_source: None,
                })
                .collect();
            f.results.insert(token, boxes);
        }
        f
    }

    fn export(root: &Path, seq: &str, frames: &[(i64, usize)]) -> ExportSummary {
        let mut e =
            FrameExport::create(Layout::OpenPcdet, root, seq, &format!("/bags/{seq}")).unwrap();
        for (i, &(stamp, _)) in frames.iter().enumerate() {
            e.write_points(i, stamp, &[[1.0, 2.0, 3.0, 4.0]]).unwrap();
        }
        e.finish(&labels_for(frames), serde_json::json!({}), 7, 0.5)
            .unwrap()
    }

    #[test]
    fn label_lines_are_centre_length_width_height_heading_and_class() {
        let dir = tempfile::tempdir().unwrap();
        let s = export(dir.path(), "seq", &[(100, 1), (200, 0)]);
        assert_eq!((s.frames, s.labeled_frames, s.boxes), (2, 1, 1));
        let text = std::fs::read_to_string(dir.path().join("labels/seq_000000.txt")).unwrap();
        assert_eq!(
            text,
            "10.0000 -2.0000 0.8000 4.5000 1.9000 1.6000 0.500000 Vehicle\n"
        );
        let tokens: Vec<&str> = text.trim().split(' ').collect();
        assert_eq!(tokens.len(), 8);
        // The frame without boxes keeps its points and an empty label file, not a split entry.
        assert!(dir.path().join("points/seq_000001.npy").exists());
        let train = std::fs::read_to_string(dir.path().join("ImageSets/train.txt")).unwrap();
        assert_eq!(train, "seq_000000\n");
    }

    #[test]
    fn sequences_split_whole_and_a_rerun_replaces_instead_of_duplicating() {
        let dir = tempfile::tempdir().unwrap();
        for seq in ["a", "b", "c", "d"] {
            export(dir.path(), seq, &[(100, 1), (200, 2), (300, 1)]);
        }
        // Re-run of one sequence, now shorter: its third frame disappears everywhere.
        let s = export(dir.path(), "b", &[(100, 1), (200, 2)]);
        assert!(!dir.path().join("points/b_000002.npy").exists());
        assert!(!dir.path().join("labels/b_000002.txt").exists());
        let read = |n: &str| -> Vec<String> {
            std::fs::read_to_string(dir.path().join("ImageSets").join(n))
                .unwrap()
                .lines()
                .map(str::to_owned)
                .collect()
        };
        let (train, val) = (read("train.txt"), read("val.txt"));
        assert_eq!((s.train + s.val), 3 * 3 + 2);
        assert_eq!((train.len(), val.len()), (s.train, s.val));
        let seq_of = |id: &String| id.split('_').next().unwrap().to_owned();
        let train_seqs: std::collections::BTreeSet<String> = train.iter().map(seq_of).collect();
        let val_seqs: std::collections::BTreeSet<String> = val.iter().map(seq_of).collect();
        assert_eq!(val_seqs.len(), 2, "half of 4 sequences");
        assert!(train_seqs.is_disjoint(&val_seqs), "never split by frame");
        let mut all: Vec<&String> = train.iter().chain(&val).collect();
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), n, "no id twice");
    }

    #[test]
    fn a_foreign_manifest_is_refused_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("manifest.json"), r#"{"format": "kitti"}"#).unwrap();
        let e = FrameExport::create(Layout::OpenPcdet, dir.path(), "s", "bag").unwrap_err();
        assert!(e.to_string().contains("manifest.json"), "{e}");
    }

    #[test]
    fn sequence_names_are_safe_file_name_prefixes() {
        assert_eq!(sequence_name(Path::new("/x/run 1.mcap")), "run_1");
        assert_eq!(sequence_name(Path::new("sim/bag")), "bag");
        assert_eq!(class_name("car"), "Vehicle");
        assert_eq!(class_name("traffic cone"), "Traffic_cone");
    }

    #[test]
    fn two_bags_of_the_same_name_are_two_sequences() {
        let dir = tempfile::tempdir().unwrap();
        let a = FrameExport::create(Layout::OpenPcdet, dir.path(), "bag", "/sim1/bag").unwrap();
        assert_eq!(a.sequence(), "bag");
        a.finish(&labels_for(&[]), serde_json::json!({}), 1, 0.5)
            .unwrap();
        let b = FrameExport::create(Layout::OpenPcdet, dir.path(), "bag", "/sim2/bag").unwrap();
        assert!(b.sequence().starts_with("bag-"), "{}", b.sequence());
        let again = FrameExport::create(Layout::OpenPcdet, dir.path(), "bag", "/sim1/bag").unwrap();
        assert_eq!(
            again.sequence(),
            "bag",
            "a re-run of the same bag resumes its sequence"
        );
    }
}
