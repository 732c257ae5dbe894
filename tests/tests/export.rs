//! Dataset export end to end: `rsu label --format nuscenes,openpcdet` on two simulated bags into
//! one folder, then a re-run of one of them; the export is then loaded by a Python check that
//! mirrors OpenPCDet's `CustomDataset` loader with numpy (tests/python/check_openpcdet.py): float32
//! N x 4 points, 8-field label lines equal to labels.json's boxes, whole sequences per split, no
//! id twice. `labels.json` is the same with and without the export.

use std::path::Path;
use std::process::Command;

use rsu_e2e::suite::{json_output, python_check, python_with, rsu, simulate, suite_bins};
use rsu_e2e::workspace_root;

fn label(bins: &Path, bag: &Path, out: &Path, formats: &str) {
    rsu(
        bins,
        &[
            "label",
            "--bag",
            &bag.display().to_string(),
            "--out",
            &out.display().to_string(),
            "--format",
            formats,
            "--val-fraction",
            "0.5",
            "--quiet",
        ],
    );
}

/// Runs the loader check; `labels` pairs each sequence with the labels.json of its run.
fn check(python: &Path, root: &Path, labels: &[(&str, &Path)]) -> serde_json::Value {
    json_output(
        Command::new(python)
            .arg(workspace_root().join("tests/python/check_openpcdet.py"))
            .arg(root)
            .args(labels.iter().map(|(s, p)| format!("{s}={}", p.display()))),
    )
}

#[test]
fn openpcdet_export_loads_as_customdataset_does_and_reruns_resume() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let Some(python) = python_with("numpy") else {
        eprintln!("skipping: RSU_PYTHON with numpy is needed (tests/setup_env.sh makes it)");
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let (sim_a, sim_b) = (dir.path().join("a"), dir.path().join("b"));
    simulate(&bins, &sim_a, 2.0, 5);
    simulate(&bins, &sim_b, 2.0, 6);

    // labels.json does not depend on the export.
    let plain = dir.path().join("plain");
    label(&bins, &sim_a.join("bag"), &plain, "nuscenes");
    let out = dir.path().join("out");
    label(&bins, &sim_a.join("bag"), &out, "nuscenes,openpcdet");
    assert_eq!(
        std::fs::read(plain.join("labels.json")).unwrap(),
        std::fs::read(out.join("labels.json")).unwrap()
    );
    let root = out.join("openpcdet");
    let labels_a = out.join("labels.json");
    let one = check(&python, &root, &[("bag", &labels_a)]);
    assert_eq!(one["val"], 0, "a lone sequence trains whole: {one}");
    assert!(one["train"].as_u64().unwrap() >= 15, "{one}");
    assert!(one["boxes"].as_u64().unwrap() > 0, "{one}");

    // A second bag (also named `bag`) into the same folder: its own sequence, half of two in val.
    let out_b = dir.path().join("out_b");
    std::fs::create_dir_all(&out_b).unwrap();
    // Both runs write into one export folder; each keeps its own labels.json.
    std::os::unix::fs::symlink(&root, out_b.join("openpcdet")).unwrap();
    label(&bins, &sim_b.join("bag"), &out_b, "nuscenes,openpcdet");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("manifest.json")).unwrap())
            .unwrap();
    let sequences = manifest["sequences"].as_object().unwrap();
    assert_eq!(sequences.len(), 2, "{:?}", sequences.keys());
    let seq_b = sequences
        .keys()
        .find(|k| k.as_str() != "bag")
        .expect("the second bag's sequence")
        .clone();
    assert!(seq_b.starts_with("bag-"), "{seq_b}");
    let labels_b = out_b.join("labels.json");
    let both = [
        ("bag", labels_a.as_path()),
        (seq_b.as_str(), labels_b.as_path()),
    ];
    let two = check(&python, &root, &both);
    let (train, val) = (two["train"].as_u64().unwrap(), two["val"].as_u64().unwrap());
    assert!(train > 0 && val > 0, "one sequence each: {two}");

    // A re-run of the first bag replaces its frames: the same ids, nothing duplicated.
    let files_before = std::fs::read_dir(root.join("points")).unwrap().count();
    label(&bins, &sim_a.join("bag"), &out, "nuscenes,openpcdet");
    let files_after = std::fs::read_dir(root.join("points")).unwrap().count();
    assert_eq!(files_before, files_after);
    let again = check(&python, &root, &both);
    assert_eq!(again, two);
    let leftovers: Vec<_> = std::fs::read_dir(root.join("points"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn kitti_export_reads_back_through_its_calibration_as_the_labels() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let Some(python) = python_with("numpy") else {
        eprintln!("skipping: RSU_PYTHON with numpy is needed (tests/setup_env.sh makes it)");
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let sim = dir.path().join("sim");
    simulate(&bins, &sim, 2.0, 8);
    let out = dir.path().join("out");
    label(&bins, &sim.join("bag"), &out, "kitti,openpcdet");
    let v = python_check(
        &python,
        "check_kitti.py",
        &[&out.join("kitti"), &out.join("labels.json")],
    );
    assert_eq!(v["frames"], 20, "{v}");
    assert!(v["boxes"].as_u64().unwrap() > 20, "{v}");
    // The KITTI points are the OpenPCDet points: the same float32 rows, no header.
    let npy = std::fs::read(out.join("openpcdet/points/bag_000005.npy")).unwrap();
    let bin = std::fs::read(out.join("kitti/velodyne/bag_000005.bin")).unwrap();
    assert_eq!(&npy[npy.len() - bin.len()..], bin.as_slice());
}

#[test]
fn openlabel_export_validates_against_the_openlabel_schema_with_one_object_per_track() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let Some(python) = python_with("jsonschema") else {
        eprintln!(
            "skipping: RSU_PYTHON with jsonschema and vcd is needed (tests/setup_env.sh makes it)"
        );
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let sim = dir.path().join("sim");
    simulate(&bins, &sim, 3.0, 9);
    let out = dir.path().join("out");
    label(&bins, &sim.join("bag"), &out, "openlabel");
    let v = python_check(
        &python,
        "check_openlabel.py",
        &[&out.join("openlabel/bag.json"), &out.join("labels.json")],
    );
    assert_eq!(v["frames"], 30, "{v}");
    assert!(v["boxes"].as_u64().unwrap() > 30, "{v}");
    // Refined labels are tracked: fewer objects than boxes, one uuid per track.
    assert!(v["tracks"].as_u64().unwrap() > 0, "{v}");
    assert_eq!(v["objects"], v["tracks"], "{v}");
}

#[test]
fn nuscenes_devkit_loads_the_detection_and_tracking_results() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    // `import nuscenes` itself pulls the rendering stack the venv leaves out: probe the package.
    let Some(python) = python_with("importlib.util; assert importlib.util.find_spec('nuscenes')")
    else {
        eprintln!(
            "skipping: RSU_PYTHON with nuscenes-devkit is needed (tests/setup_env.sh makes it)"
        );
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let sim = dir.path().join("sim");
    simulate(&bins, &sim, 3.0, 10);
    let out = dir.path().join("out");
    label(&bins, &sim.join("bag"), &out, "nuscenes,nuscenes-tracking");
    let v = python_check(
        &python,
        "check_nuscenes_devkit.py",
        &[
            &out.join("labels.json"),
            &out.join("nuscenes-tracking/results.json"),
        ],
    );
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("labels.json")).unwrap()).unwrap();
    let n: usize = labels["results"]
        .as_object()
        .unwrap()
        .values()
        .map(|b| b.as_array().unwrap().len())
        .sum();
    assert_eq!(v["detection_samples"], 30, "{v}");
    assert_eq!(v["detection_boxes"], n as u64, "{v}");
    assert_eq!(v["tracking_samples"], 30, "{v}");
    assert_eq!(
        v["tracking_boxes"], n as u64,
        "refined labels all carry a track id: {v}"
    );
    assert!(v["tracks"].as_u64().unwrap() > 3, "{v}");
}
