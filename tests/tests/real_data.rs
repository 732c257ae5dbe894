//! Real roadside data end to end (issue 16's validation set): every TUMTraf frame in
//! `../shared/data` -> `rsu import tumtraf` (bag with /tf_static, gt.json in `s110_base`) ->
//! `rsu label` (the default method, and single-frame multi-scale discovery) -> `rsu eval --json`;
//! prints recall by GT point count and range and the false boxes per frame.
//!
//! What it holds (data the project did not make, so these are real checks of the import): the
//! bag's frames are the ground truth's frames, and each labeled vehicle's box, placed in the site
//! frame through the calibration, contains the number of points its `num_points` attribute says;
//! the official `mcap` reader with `mcap-ros2-support` decodes the bag through its own schemas.
//! The default method must label the frames (short tracklets are scored down, not dropped). The
//! label-quality targets of issue 16 are printed, not asserted (they are not met yet).
//!
//! Skips with a message when `../shared/data` (or `RSU_SHARED_DATA`) is absent.

use std::path::{Path, PathBuf};
use std::process::Command;

use rsu_e2e::suite::{bin_dir, json_output, mcap_file, python_check, python_with, rsu};
use rsu_e2e::workspace_root;
use rsu_perception::labels::{DetectionFile, VEHICLE};
use rsu_pipeline::{BagSource, BagSourceOptions, FrameAssembler, for_each_frame};

fn shared_data() -> PathBuf {
    std::env::var_os("RSU_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("../shared/data"))
}

/// `rsu eval --json` of `pred` against `gt`.
fn eval(bins: &Path, gt: &Path, pred: &Path) -> serde_json::Value {
    json_output(
        Command::new(bins.join("rsu"))
            .args(["eval", "--json", "--gt"])
            .arg(gt)
            .arg("--pred")
            .arg(pred),
    )
}

fn buckets(v: &serde_json::Value, key: &str) -> String {
    v[key]
        .as_object()
        .map(|m| {
            m.iter()
                .filter(|(_, b)| b["n_gt"].as_u64() > Some(0))
                .map(|(k, b)| format!("{k} {}/{}", b["n_matched"], b["n_gt"]))
                .collect::<Vec<_>>()
                .join("  ")
        })
        .unwrap_or_default()
}

#[test]
fn tumtraf_frames_import_with_exact_ground_truth_and_label_end_to_end() {
    let src = shared_data().join("tumtraf_s110_south");
    if !src.is_dir() {
        eprintln!(
            "skipped: {} is absent (the real LiDAR samples; set RSU_SHARED_DATA to their folder)",
            src.display()
        );
        return;
    }
    let bins = bin_dir();
    assert!(bins.join("rsu").is_file(), "cargo test builds rsu");
    let dir = tempfile::tempdir().expect("tempdir");
    let tum = dir.path().join("tum");
    rsu(
        &bins,
        &[
            "import",
            "tumtraf",
            "--src",
            &src.display().to_string(),
            "--out",
            &tum.display().to_string(),
            "--quiet",
        ],
    );
    let gt = DetectionFile::read(&tum.join("gt.json")).expect("gt.json");
    assert_eq!(gt.meta["site_frame"], "s110_base");

    // Every bag frame is a GT frame, and each vehicle box holds its labeled points.
    let mut bag =
        BagSource::open(&tum.join("bag"), &BagSourceOptions::default()).expect("opens the bag");
    let mut asm = FrameAssembler::new(bag.placer.topics().to_vec(), 50_000_000);
    let mut frames = 0;
    let mut checked = 0;
    for_each_frame(&mut bag, &mut asm, None, |f| {
        frames += 1;
        let token = DetectionFile::token(f.stamp_ns);
        let boxes = gt
            .results
            .get(&token)
            .unwrap_or_else(|| panic!("bag frame {token} is not in gt.json"));
        for b in boxes.iter().filter(|b| b.detection_name == VEHICLE) {
            let Some(labeled) = b.num_pts.filter(|n| *n >= 20) else {
                continue;
            };
            let (s, c) = (b.yaw().sin(), b.yaw().cos());
            let [w, l, h] = b.size;
            let inside = f
                .clouds
                .iter()
                .flat_map(|c| c.xyz_site.iter())
                .filter(|p| {
                    let d = [
                        f64::from(p[0]) - b.translation[0],
                        f64::from(p[1]) - b.translation[1],
                        f64::from(p[2]) - b.translation[2],
                    ];
                    let (x, y) = (c * d[0] + s * d[1], -s * d[0] + c * d[1]);
                    x.abs() <= l / 2.0 && y.abs() <= w / 2.0 && d[2].abs() <= h / 2.0
                })
                .count();
            let ratio = inside as f64 / f64::from(labeled);
            assert!(
                (0.9..=1.25).contains(&ratio),
                "{token}: box {:?} holds {inside} points, its label says {labeled}",
                b.track_id
            );
            checked += 1;
        }
        Ok(())
    })
    .expect("reads the bag");
    assert_eq!(frames, gt.results.len());
    assert!(
        checked >= 5,
        "only {checked} vehicle boxes with >= 20 points"
    );

    // The official MCAP reader with mcap-ros2-support decodes the imported bag through its
    // embedded schemas.
    if let Some(python) = python_with("mcap_ros2") {
        let mcap = mcap_file(&tum.join("bag"));
        let v = python_check(&python, "check_mcap_ros2.py", &[&mcap]);
        let cloud = &v["/s110_lidar_ouster_south/points"];
        assert_eq!(cloud["count"], frames as u64, "{v}");
        assert_eq!(cloud["frame_ids"][0], "s110_lidar_ouster_south", "{v}");
        assert_eq!(cloud["points"], 49_835 * frames as u64, "{v}");
        assert_eq!(v["/tf_static"]["transforms"][0][0], "s110_base", "{v}");
    } else {
        eprintln!(
            "mcap check skipped: RSU_PYTHON with mcap-ros2-support is needed (tests/setup_env.sh)"
        );
    }

    let mut report = Vec::new();
    let mut default_method = serde_json::Value::Null;
    for method in ["refined", "multiscale"] {
        let out = dir.path().join(method);
        rsu(
            &bins,
            &[
                "label",
                "--bag",
                &tum.join("bag").display().to_string(),
                "--out",
                &out.display().to_string(),
                "--method",
                method,
                "--quiet",
            ],
        );
        let labels = DetectionFile::read(&out.join("labels.json")).expect("labels.json");
        // A bag shorter than the window still labels every frame.
        assert_eq!(
            labels.results.keys().collect::<Vec<_>>(),
            gt.results.keys().collect::<Vec<_>>(),
            "{method}"
        );
        // The default method never returns nothing: a recording too short for tracking keeps
        // its discovered objects, scored down (short tracklets).
        let n: usize = labels.results.values().map(Vec::len).sum();
        assert!(n > 0, "{method}: no label at all");
        if method == "refined" {
            let top = labels
                .results
                .values()
                .flatten()
                .map(|b| b.detection_score)
                .fold(0.0, f64::max);
            assert!(top < 0.1, "one-frame tracklets are scored down: {top}");
        }
        let v = eval(&bins, &tum.join("gt.json"), &out.join("labels.json"));
        if method == "refined" {
            default_method = v.clone();
        }
        report.push(format!(
            "{method:<10} GT {} pred {}  recall BEV0.3 {:.2}  precision {:.2}  false boxes/frame {:.2}\n           by points: {}\n           by range:  {}",
            v["n_gt"],
            v["n_pred"],
            v["recall_bev_iou03"].as_f64().unwrap_or(0.0),
            v["precision_bev_iou03"].as_f64().unwrap_or(0.0),
            v["false_boxes_bev_iou03_per_frame"].as_f64().unwrap_or(0.0),
            buckets(&v, "recall_bev_iou03_by_points"),
            buckets(&v, "recall_bev_iou03_by_range"),
        ));
    }
    eprintln!(
        "TUMTraf S110 real frames ({frames}; {checked} vehicle boxes checked against their point counts), within 50 m:\n{}",
        report.join("\n")
    );

    // What the default method reaches on these frames, held as a floor so a change that loses
    // it fails here (issue 16's targets: 80 % of the vehicles with >= 50 points, not met yet; at
    // most 1 false box per frame, met since ground islands).
    let (matched, labeled) = ["50<=pts<150", "pts>=150"]
        .iter()
        .map(|k| &default_method["recall_bev_iou03_by_points"][k])
        .fold((0, 0), |(m, n), b| {
            (
                m + b["n_matched"].as_u64().unwrap_or(0),
                n + b["n_gt"].as_u64().unwrap_or(0),
            )
        });
    let false_boxes = default_method["false_boxes_bev_iou03_per_frame"]
        .as_f64()
        .unwrap_or(f64::INFINITY);
    eprintln!(
        "default method: {matched} of {labeled} vehicles with >= 50 points found (target 80 %), {false_boxes:.2} false boxes per frame (target <= 1)"
    );
    assert!(
        labeled > 0 && 4 * matched >= 3 * labeled,
        "{matched} of {labeled} vehicles with >= 50 points found (was 3 of 4)"
    );
    assert!(
        false_boxes <= 1.0,
        "{false_boxes} false boxes per frame (was 1)"
    );
}
