//! End to end on `config/scenarios/truck_queue.yaml` (issue 16, dense queues of heavy vehicles):
//! buses, trucks and semis queued 1.5 m apart beside each other, a tilted sensor that never sees
//! the road of the side arm behind it. `rsu simulate`, `rsu label` (default method), then the
//! evaluation's recall per category.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::path::Path;
use std::process::{Command, Output};

use rsu_perception::eval::{EvalConfig, EvalResult, evaluate};
use rsu_perception::labels::DetectionFile;

fn rsu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsu"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn label_and_evaluate(sim: &Path, out: &Path, extra: &[&str]) -> EvalResult {
    let bag = sim.join("bag");
    let mut args = vec![
        "label",
        "--bag",
        bag.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    ok(&rsu(&args));
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    evaluate(&gt, &labels, &EvalConfig::default()).unwrap()
}

/// Recall over the GT with at least 50 points: all of it, and the buses'.
fn dense_recall(r: &EvalResult) -> (f64, f64) {
    let dense: Vec<_> = r
        .recall_bev_iou03_by_points
        .iter()
        .filter(|(k, _)| k.as_str() == "50<=pts<150" || k.as_str() == "pts>=150")
        .map(|(_, b)| *b)
        .collect();
    let matched: usize = dense.iter().map(|b| b.n_matched).sum();
    let total: usize = dense.iter().map(|b| b.n_gt).sum();
    let bus = r.recall_bev_iou03_by_category_min50pts["bus"];
    assert!(
        total > 500 && bus.n_gt > 100,
        "{total} GT, {} buses",
        bus.n_gt
    );
    (matched as f64 / total as f64, bus.recall)
}

#[test]
fn queued_buses_and_trucks_are_found_where_the_road_beneath_them_is_never_seen() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/truck_queue.yaml");
    ok(&rsu(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--duration-s",
        "20",
        "--seed",
        "7",
        "--out",
        sim.to_str().unwrap(),
    ]));
    let on = label_and_evaluate(&sim, &dir.path().join("on"), &[]);
    let (all_on, bus_on) = dense_recall(&on);
    // Measured: 95.2 % of the vehicles with >= 50 points, 98.6 % of the buses (README, wide
    // smoothness check); the floors leave room for noise, not for the roofs taken for ground.
    assert!(
        all_on >= 0.93,
        "recall of vehicles with >= 50 points {all_on}"
    );
    assert!(bus_on >= 0.95, "recall of buses with >= 50 points {bus_on}");
    // The ground model's wide smoothness check is what finds them: without it the side arm's
    // ground is learned on the roofs (measured 91.1 % / 93.0 %).
    let params = dir.path().join("narrow.params.yaml");
    std::fs::write(
        &params,
        "/**:\n  ros__parameters:\n    discovery:\n      ground: {smooth_wide_radius_cells: 0}\n",
    )
    .unwrap();
    let off = label_and_evaluate(
        &sim,
        &dir.path().join("off"),
        &["--params-file", params.to_str().unwrap()],
    );
    let (all_off, bus_off) = dense_recall(&off);
    assert!(
        all_off < all_on && bus_off < bus_on,
        "narrow check only: {all_off} / {bus_off}, with the wide one: {all_on} / {bus_on}"
    );
}
