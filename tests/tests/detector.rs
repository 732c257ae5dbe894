//! The detector end to end through the CLI contracts: `rsu label` labels a simulated recording,
//! `rsu train` trains a small detector on those labels (a tiny grid, a few hundred steps), `rsu
//! infer` runs it on a held-out recording and `rsu eval` scores it against that recording's
//! ground truth; a second `rsu train` resumes the checkpoint; `rsu self-train` takes that
//! checkpoint as its first round and runs a second one on its refined pseudo-labels; `rsu
//! fine-tune` tunes it on a few ground-truth frames; `source: detector` labels a recording with
//! it, offline and through the node suite (inside launch_scripts/netns.sh).

use std::path::Path;
use std::process::Command;

use rsu_e2e::suite::{json_output, rsu, simulate, suite_bins};
use rsu_e2e::{in_private_netns, workspace_root};

/// DDS domain of the replay through the nodes (others running beside it use their own).
const DOMAIN_ID: &str = "41";

/// Epochs of the first run (the resumed run adds one).
const EPOCHS: usize = 6;
/// The tiny grid: 25.6 m around the site origin at 0.8 m (64 x 64 cells).
const RANGE_M: &str = "25.6";
/// Evaluation range, inside the grid.
const EVAL_RANGE_M: &str = "24";
/// The held-out mAP the test asks for. A net that has learned nothing scores 0 (its heatmap
/// stays at the 0.1 prior everywhere: no peak reaches a box); with the steps below it measured
/// 0.57 here (seed 0; 0.75-0.83 before the seed covered the initial weights). 0.3 leaves room
/// for other CPUs' float rounding while still failing a detector that finds fewer than about a
/// third of the vehicles where they are.
const MIN_HELD_OUT_MAP: f64 = 0.3;

/// The pseudo-labels' mAP on the training recording the test asks for, each round: the tiny
/// detector's boxes after tracking and refinement. MEASURED below; chosen with room for other
/// CPUs' rounding, and far above what an untrained detector's (no box) would score.
const MIN_PSEUDO_LABEL_MAP: f64 = 0.3;

fn train(bins: &Path, bag: &Path, labels: &Path, ckpt: &Path, epochs: usize) {
    rsu(
        bins,
        &[
            "train",
            "--bags",
            &bag.display().to_string(),
            "--labels",
            &labels.display().to_string(),
            "--out",
            &ckpt.display().to_string(),
            "--epochs",
            &epochs.to_string(),
            "--range-m",
            RANGE_M,
            "--width",
            "8",
            "--out-stride",
            "1",
            "--learning-rate",
            "3e-3",
            "--quiet",
        ],
    );
}

fn manifest(ckpt: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(ckpt.join("checkpoint.json")).expect("checkpoint.json");
    serde_json::from_str(&text).expect("checkpoint.json is JSON")
}

#[test]
fn detector_trained_on_discovered_labels_finds_vehicles_in_a_held_out_recording() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let dir = tempfile::tempdir().expect("tempdir");
    let (train_sim, held_out) = (dir.path().join("train"), dir.path().join("held_out"));
    simulate(&bins, &train_sim, 12.0, 21);
    simulate(&bins, &held_out, 4.0, 22);
    let labels_dir = train_sim.join("labels");
    rsu(
        &bins,
        &[
            "label",
            "--bag",
            &train_sim.join("bag").display().to_string(),
            "--out",
            &labels_dir.display().to_string(),
            "--quiet",
        ],
    );
    let labels = labels_dir.join("labels.json");
    let ckpt = dir.path().join("ckpt");
    train(&bins, &train_sim.join("bag"), &labels, &ckpt, EPOCHS);

    let m = manifest(&ckpt);
    let history = m["history"].as_array().expect("history");
    assert_eq!(history.len(), EPOCHS);
    let loss = |i: usize| history[i]["train_loss"].as_f64().expect("train_loss");
    let val = |i: usize| history[i]["val_loss"].as_f64().expect("val_loss");
    eprintln!(
        "train loss {:.3} -> {:.3}, val {:.3} -> {:.3}, {} steps",
        loss(0),
        loss(EPOCHS - 1),
        val(0),
        val(EPOCHS - 1),
        m["steps_done"]
    );
    assert!(loss(EPOCHS - 1) < 0.6 * loss(0), "training loss must fall");
    assert!(val(EPOCHS - 1) < val(0), "validation loss must fall");
    assert!(ckpt.join("model.safetensors").is_file());
    assert!(ckpt.join("loss.png").is_file());

    let out = dir.path().join("infer");
    rsu(
        &bins,
        &[
            "infer",
            "--bag",
            &held_out.join("bag").display().to_string(),
            "--checkpoint",
            &ckpt.display().to_string(),
            "--out",
            &out.display().to_string(),
            "--quiet",
        ],
    );
    let pred: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("labels.json")).expect("labels.json"),
    )
    .expect("labels.json is JSON");
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(held_out.join("gt.json")).expect("gt"))
            .expect("gt is JSON");
    let keys = |v: &serde_json::Value| {
        v["results"]
            .as_object()
            .expect("results")
            .keys()
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(keys(&pred), keys(&gt), "every frame of the bag has a key");
    let eval = json_output(Command::new(bins.join("rsu")).args([
        "eval",
        "--gt",
        &held_out.join("gt.json").display().to_string(),
        "--pred",
        &out.join("labels.json").display().to_string(),
        "--range-m",
        EVAL_RANGE_M,
        "--json",
    ]));
    let map = eval["mAP"].as_f64().expect("mAP");
    eprintln!(
        "held-out mAP {map:.3} NDS {:.3} recall BEV 0.3 {:.3}",
        eval["NDS"], eval["recall_bev_iou03"]
    );
    assert!(map >= MIN_HELD_OUT_MAP, "held-out mAP {map}");

    // Resume: one more epoch on top of the checkpoint.
    train(&bins, &train_sim.join("bag"), &labels, &ckpt, EPOCHS + 1);
    let m2 = manifest(&ckpt);
    assert_eq!(m2["epochs_done"], EPOCHS + 1);
    assert_eq!(m2["history"].as_array().expect("history").len(), EPOCHS + 1);
    assert_eq!(
        m2["history"][0], m["history"][0],
        "the first epochs are kept"
    );

    self_train_from(&bins, dir.path(), &train_sim, &held_out, &ckpt, &keys(&gt));
    fine_tune_from(&bins, dir.path(), &train_sim, &held_out);
    detector_source_from(&bins, dir.path(), &held_out);
}

/// `source: detector`: `rsu label` with a params file naming the last self-training round's
/// checkpoint labels the held-out recording from the detector's boxes (tracked, refined); the
/// node suite replaying the same bag with the same file (`rsu_discovery` running the detector
/// live) writes exactly those labels.
fn detector_source_from(bins: &Path, dir: &Path, held_out: &Path) {
    let ckpt = dir.join("self_train/round-2/checkpoint");
    // The discovery node's own section: the tracker and recorder reject keys they do not know.
    let params = dir.join("detector_source.yaml");
    std::fs::write(
        &params,
        format!(
            "/rsu_discovery:\n  ros__parameters:\n    source: detector\n    detector:\n      checkpoint: \"{}\"\n",
            ckpt.display()
        ),
    )
    .expect("writes the params file");
    let bag = held_out.join("bag").display().to_string();
    let offline = dir.join("detector_source");
    let params_arg = params.display().to_string();
    rsu(
        bins,
        &[
            "label",
            "--bag",
            &bag,
            "--params-file",
            &params_arg,
            "--out",
            &offline.display().to_string(),
            "--quiet",
        ],
    );
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{p:?}: {e}")))
            .unwrap_or_else(|e| panic!("{p:?}: {e}"))
    };
    let labels = read(&offline.join("labels.json"));
    assert_eq!(labels["meta"]["source"], "detector");
    assert_eq!(labels["meta"]["checkpoint"], ckpt.display().to_string());
    let eval = json_output(Command::new(bins.join("rsu")).args([
        "eval",
        "--gt",
        &held_out.join("gt.json").display().to_string(),
        "--pred",
        &offline.join("labels.json").display().to_string(),
        "--range-m",
        EVAL_RANGE_M,
        "--json",
    ]));
    let map = eval["mAP"].as_f64().expect("mAP");
    eprintln!(
        "source: detector, held-out labels mAP {map:.3} NDS {:.3}",
        eval["NDS"]
    );
    assert!(
        map >= MIN_PSEUDO_LABEL_MAP,
        "source: detector labels mAP {map}"
    );

    if !in_private_netns() {
        eprintln!(
            "skipping the replay through the nodes: run inside launch_scripts/netns.sh (DDS)"
        );
        return;
    }
    let replayed = dir.join("detector_source_replay");
    let status = Command::new(workspace_root().join("launch_scripts/replay.sh"))
        .args(["--bag", &bag, "--out", &replayed.display().to_string()])
        .args(["--rate", "1.0", "--params-file", &params_arg])
        .env("RSU_BIN_DIR", bins)
        .env("ROS_DOMAIN_ID", DOMAIN_ID)
        .status()
        .expect("runs replay.sh");
    let log = std::fs::read_to_string(replayed.join("logs/rsu_discovery.log")).unwrap_or_default();
    assert!(
        status.success(),
        "replay.sh failed; rsu_discovery's log:\n{log}"
    );
    assert!(log.contains("loaded the detector"), "{log}");
    let live = read(&replayed.join("labels.json"));
    assert_eq!(
        live["results"], labels["results"],
        "the nodes with source: detector write the labels of rsu label"
    );
}

/// `rsu fine-tune` from the last self-training round on 10 ground-truth frames: the least
/// confident frames, spread over the recording, alone and mixed with the other frames'
/// pseudo-labels; the fine-tuned detector still finds the held-out vehicles.
fn fine_tune_from(bins: &Path, dir: &Path, train_sim: &Path, held_out: &Path) {
    let last = dir.join("self_train/round-2");
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{p:?}: {e}")))
            .unwrap_or_else(|e| panic!("{p:?}: {e}"))
    };
    for mixed in [None, Some("2")] {
        let out = dir.join(if mixed.is_some() {
            "ft_mixed"
        } else {
            "ft_plain"
        });
        let mut args = vec![
            "fine-tune".to_owned(),
            "--checkpoint".into(),
            last.join("checkpoint").display().to_string(),
            "--bags".into(),
            train_sim.join("bag").display().to_string(),
            "--manual".into(),
            train_sim.join("gt.json").display().to_string(),
            "--labels".into(),
            last.join("labels/0.json").display().to_string(),
            "--frames".into(),
            "10".into(),
            "--epochs".into(),
            "3".into(),
            "--out".into(),
            out.display().to_string(),
            "--quiet".into(),
        ];
        if let Some(m) = mixed {
            args.extend(["--mixed".into(), m.into()]);
        }
        rsu(bins, &args.iter().map(String::as_str).collect::<Vec<_>>());
        let sel = read(&out.join("selection.json"));
        let chosen = sel["chosen"].as_array().expect("chosen");
        assert_eq!(chosen.len(), 10);
        let frames: Vec<u64> = chosen
            .iter()
            .map(|c| c["frame"].as_u64().expect("frame"))
            .collect();
        // 120 frames, 10 chosen: at least 6 apart (half the even spacing).
        assert!(frames.windows(2).all(|w| w[1] >= w[0] + 6), "{frames:?}");
        let manual = read(&out.join("manual/0.json"));
        let tokens: Vec<&str> = chosen
            .iter()
            .map(|c| c["sample_token"].as_str().expect("token"))
            .collect();
        let manual_tokens: Vec<&str> = manual["results"]
            .as_object()
            .expect("results")
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(
            manual_tokens, tokens,
            "the manual labels of the chosen frames only"
        );
        let m = manifest(&out.join("checkpoint"));
        assert_eq!(
            m["initialized_from"],
            last.join("checkpoint").display().to_string()
        );
        let trained_frames: u64 = m["trained_on"]
            .as_array()
            .expect("trained_on")
            .iter()
            .map(|t| t["train_frames"].as_u64().expect("train_frames"))
            .sum();
        if mixed.is_some() {
            let pseudo = read(&out.join("pseudo/0.json"));
            let n = pseudo["results"].as_object().expect("results").len() as u64;
            assert!(tokens.iter().all(|t| pseudo["results"].get(*t).is_none()));
            assert_eq!(
                trained_frames,
                2 * 10 + n,
                "the chosen frames twice, the rest once"
            );
        } else {
            assert_eq!(trained_frames, 10);
        }
        let pred = out.join("infer");
        rsu(
            bins,
            &[
                "infer",
                "--bag",
                &held_out.join("bag").display().to_string(),
                "--checkpoint",
                &out.join("checkpoint").display().to_string(),
                "--out",
                &pred.display().to_string(),
                "--quiet",
            ],
        );
        let eval = json_output(Command::new(bins.join("rsu")).args([
            "eval",
            "--gt",
            &held_out.join("gt.json").display().to_string(),
            "--pred",
            &pred.join("labels.json").display().to_string(),
            "--range-m",
            EVAL_RANGE_M,
            "--json",
        ]));
        let map = eval["mAP"].as_f64().expect("mAP");
        eprintln!(
            "fine-tuned (mixed {mixed:?}): held-out mAP {map:.3} NDS {:.3}",
            eval["NDS"]
        );
        assert!(map >= MIN_HELD_OUT_MAP, "fine-tuned held-out mAP {map}");
    }
}

/// `rsu self-train` with `ckpt` as round 1 and one more round warm-started from it: pseudo-labels
/// of the training bag refined through the tracker, the table, and a rerun that finds every
/// round done.
fn self_train_from(
    bins: &Path,
    dir: &Path,
    train_sim: &Path,
    held_out: &Path,
    ckpt: &Path,
    held_out_keys: &[String],
) {
    let out = dir.join("self_train");
    let train_gt = train_sim.join("gt.json");
    let out_arg = out.display().to_string();
    let args = [
        "self-train",
        "--out",
        &out_arg,
        "--bags",
        &train_sim.join("bag").display().to_string(),
        "--labels",
        &train_sim.join("labels/labels.json").display().to_string(),
        "--first",
        &ckpt.display().to_string(),
        "--rounds",
        "2",
        "--epochs",
        "2",
        "--learning-rate",
        "3e-3",
        "--eval-bag",
        &held_out.join("bag").display().to_string(),
        "--eval-gt",
        &held_out.join("gt.json").display().to_string(),
        "--gt",
        &train_gt.display().to_string(),
        "--eval-range-m",
        EVAL_RANGE_M,
        "--quiet",
    ];
    rsu(bins, &args);
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{p:?}: {e}")))
            .unwrap_or_else(|e| panic!("{p:?}: {e}"))
    };
    let rounds = read(&out.join("rounds.json"));
    let rows = rounds.as_array().expect("rounds.json is a list");
    assert_eq!(rows.len(), 3, "round 0 (the input labels) and 2 rounds");
    eprintln!(
        "{}",
        std::fs::read_to_string(out.join("rounds.md")).expect("rounds.md")
    );
    assert!(out.join("rounds.png").is_file());
    let score = |r: usize, of: &str, key: &str| {
        rows[r][of][key]
            .as_f64()
            .unwrap_or_else(|| panic!("round {r} {of}.{key}: {}", rows[r]))
    };
    for r in 1..=2 {
        let map = score(r, "detector", "mAP");
        assert!(map >= MIN_HELD_OUT_MAP, "round {r}: held-out mAP {map}");
        // Pseudo-labels: every frame of the training bag keyed, boxes tracked (track ids)
        // and scored against the training bag's ground truth.
        let labels = read(&out.join(format!("round-{r}/labels/0.json")));
        let results = labels["results"].as_object().expect("results");
        let gt = read(&train_gt);
        let gt_keys: Vec<&String> = gt["results"].as_object().expect("results").keys().collect();
        assert_eq!(results.keys().collect::<Vec<_>>(), gt_keys);
        let boxes: Vec<&serde_json::Value> = results
            .values()
            .flat_map(|v| v.as_array().expect("boxes"))
            .collect();
        assert!(
            boxes.len() > 100,
            "round {r}: {} pseudo-labels",
            boxes.len()
        );
        assert!(
            boxes.iter().all(|b| b["track_id"].is_string()),
            "refined through the tracker"
        );
        assert_eq!(labels["meta"]["round"], r);
        let map = score(r, "labels", "mAP");
        assert!(
            map >= MIN_PSEUDO_LABEL_MAP,
            "round {r}: pseudo-label mAP {map}"
        );
        let eval = read(&out.join(format!("round-{r}/eval/labels.json")));
        let keys: Vec<&String> = eval["results"]
            .as_object()
            .expect("results")
            .keys()
            .collect();
        assert_eq!(keys.len(), held_out_keys.len());
    }
    let m = manifest(&out.join("round-2/checkpoint"));
    assert_eq!(m["initialized_from"], ckpt.display().to_string());
    assert_eq!(m["epochs_done"], 2);
    assert_eq!(
        m["trained_on"][0]["labels"],
        out.join("round-1/labels/0.json").display().to_string()
    );

    // Run again: every round is found done and the table is the same.
    rsu(bins, &args);
    let again = read(&out.join("rounds.json"));
    for (a, b) in again.as_array().expect("list").iter().zip(rows) {
        for key in ["detector", "labels", "label_boxes", "kept_detections"] {
            assert_eq!(a[key], b[key], "{key}");
        }
    }
}

#[test]
fn train_names_a_bag_without_matching_labels() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let dir = tempfile::tempdir().expect("tempdir");
    simulate(&bins, &dir.path().join("a"), 1.0, 1);
    let labels = dir.path().join("other.json");
    std::fs::write(&labels, r#"{"meta": {}, "results": {"5": []}}"#).expect("write");
    let out = Command::new(bins.join("rsu"))
        .args(["train", "--bags"])
        .arg(dir.path().join("a/bag"))
        .arg("--labels")
        .arg(&labels)
        .arg("--out")
        .arg(dir.path().join("ck"))
        .output()
        .expect("run rsu");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no frame of") && err.contains("other.json"),
        "{err}"
    );
    let two = Command::new(bins.join("rsu"))
        .args(["train", "--bags", "x,y", "--labels", "z", "--out"])
        .arg(dir.path().join("ck"))
        .output()
        .expect("run rsu");
    assert!(String::from_utf8_lossy(&two.stderr).contains("one labels file per bag"));
}
