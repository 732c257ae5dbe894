//! `rsu eval --gt GT.json --pred PRED.json [--range-m 50] [--json] [--mot]`: nuScenes detection
//! metrics of the merged vehicle class (as nuscenes-devkit computes them) plus recall at BEV / 3D
//! IoU 0.3; with `--mot`, CLEAR MOT tracking metrics too (the predictions need track ids).
//!
//! Boxes listed under a key other than their `sample_token`, and predictions for samples the GT
//! lacks, are warned about and counted (table and `--json`); `--strict` makes them fatal.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rsu_perception::eval::mot::{self, MotConfig, MotResult};
use rsu_perception::eval::{self, EvalConfig, EvalResult, TokenAudit};
use rsu_perception::labels::DetectionFile;

/// Arguments of `rsu eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Ground truth: a nuScenes detection-results JSON (e.g. `rsu simulate`'s gt.json).
    #[arg(long)]
    pub gt: PathBuf,
    /// Predictions or labels to evaluate, same format (e.g. `rsu label`'s labels.json).
    #[arg(long)]
    pub pred: PathBuf,
    /// Boxes count only when their BEV distance from the site origin is below this, metres.
    #[arg(long, default_value_t = 50.0)]
    pub range_m: f64,
    /// Print one JSON object (mAP, NDS, NDS_no_attr, ATE, ASE, AOE, AVE, AP, recall_*, n_gt, n_pred).
    #[arg(long)]
    pub json: bool,
    /// Also compute CLEAR MOT tracking metrics (MOTA, MOTP, ID switches, fragmentations; 2 m
    /// centre matching); every prediction must carry a `track_id`. In --json, under key `mot`.
    #[arg(long)]
    pub mot: bool,
    /// Fail (non-zero exit, naming the first offending token) when a box is listed under a key
    /// other than its `sample_token` or a prediction's sample is not in the GT, instead of
    /// warning and counting.
    #[arg(long)]
    pub strict: bool,
}

/// Reads both files; errors name the offending file.
fn read_pair(gt: &Path, pred: &Path) -> anyhow::Result<(DetectionFile, DetectionFile)> {
    let gt_file = DetectionFile::read(gt)
        .with_context(|| format!("reading ground truth {}", gt.display()))?;
    let pred_file = DetectionFile::read(pred)
        .with_context(|| format!("reading predictions {}", pred.display()))?;
    Ok((gt_file, pred_file))
}

/// Checks sample tokens: with `strict`, the first issue is an error; otherwise each kind found is
/// logged as a warning with its count (the counts also reach the result).
fn check_loaded_tokens(
    gt_file: &DetectionFile,
    pred_file: &DetectionFile,
    gt: &Path,
    pred: &Path,
    strict: bool,
) -> anyhow::Result<TokenAudit> {
    let audit = eval::audit_tokens(gt_file, pred_file);
    if let Some(first) = &audit.first {
        if strict {
            anyhow::bail!(
                "--strict: {first} ({} against ground truth {})",
                pred.display(),
                gt.display()
            );
        }
        tracing::warn!(
            gt_token_mismatch = audit.gt_token_mismatch,
            pred_token_mismatch = audit.pred_token_mismatch,
            pred_samples_not_in_gt = audit.pred_samples_not_in_gt,
            pred_boxes_not_in_gt = audit.pred_boxes_not_in_gt,
            "sample tokens do not line up (first: {first}); such boxes score as false positives or under their own token; --strict makes this an error"
        );
    }
    Ok(audit)
}

/// Reads both files and computes CLEAR MOT; errors name the offending file.
pub fn evaluate_mot_files(gt: &Path, pred: &Path, range_m: f64) -> anyhow::Result<MotResult> {
    let (gt_file, pred_file) = read_pair(gt, pred)?;
    let cfg = MotConfig {
        range_m,
        ..MotConfig::default()
    };
    mot::evaluate_mot(&gt_file, &pred_file, &cfg).with_context(|| {
        format!(
            "tracking metrics of {} against ground truth {}",
            pred.display(),
            gt.display()
        )
    })
}

/// Reads both files and evaluates them; errors name the offending file.
pub fn evaluate_files(gt: &Path, pred: &Path, range_m: f64) -> anyhow::Result<EvalResult> {
    check_range(range_m)?;
    let (gt_file, pred_file) = read_pair(gt, pred)?;
    evaluate_loaded(&gt_file, &pred_file, gt, pred, range_m)
}

fn check_range(range_m: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        range_m.is_finite() && range_m > 0.0,
        "--range-m must be a positive number of metres, got {range_m}"
    );
    Ok(())
}

fn evaluate_loaded(
    gt_file: &DetectionFile,
    pred_file: &DetectionFile,
    gt: &Path,
    pred: &Path,
    range_m: f64,
) -> anyhow::Result<EvalResult> {
    let cfg = EvalConfig {
        range_m,
        ..EvalConfig::default()
    };
    eval::evaluate(gt_file, pred_file, &cfg).with_context(|| {
        format!(
            "evaluating {} against ground truth {}",
            pred.display(),
            gt.display()
        )
    })
}

/// The text `rsu eval` prints: the human table, or pretty JSON with `json`.
pub fn render(result: &EvalResult, json: bool) -> anyhow::Result<String> {
    if json {
        let mut s = serde_json::to_string_pretty(result).context("serialising the result")?;
        s.push('\n');
        Ok(s)
    } else {
        Ok(eval::table(result))
    }
}

/// Runs `rsu eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    check_range(args.range_m)?;
    let (gt_file, pred_file) = read_pair(&args.gt, &args.pred)?;
    check_loaded_tokens(&gt_file, &pred_file, &args.gt, &args.pred, args.strict)?;
    let result = evaluate_loaded(&gt_file, &pred_file, &args.gt, &args.pred, args.range_m)?;
    let tracking = if args.mot {
        Some(evaluate_mot_files(&args.gt, &args.pred, args.range_m)?)
    } else {
        None
    };
    match (&tracking, args.json) {
        (Some(m), true) => {
            let mut v = serde_json::to_value(&result).context("serialising the result")?;
            v["mot"] = serde_json::to_value(m).context("serialising the tracking result")?;
            println!("{}", serde_json::to_string_pretty(&v)?);
        }
        (Some(m), false) => print!("{}{}", render(&result, false)?, mot::table(m)),
        (None, json) => print!("{}", render(&result, json)?),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_tokens(gt: &Path, pred: &Path, strict: bool) -> anyhow::Result<TokenAudit> {
        let (gt_file, pred_file) = read_pair(gt, pred)?;
        check_loaded_tokens(&gt_file, &pred_file, gt, pred, strict)
    }
    use rsu_perception::labels::{DetectionBox, VEHICLE};

    fn gt_file() -> DetectionFile {
        let mut f = DetectionFile::default();
        for (i, (x, y, yaw)) in [
            (4.0, 2.0, 0.1),
            (-20.0, 11.0, 1.9),
            (35.0, -8.0, -2.5),
            (70.0, 0.0, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let token = DetectionFile::token(1_000_000_000 + (i as i64 % 2) * 100_000_000);
            f.results
                .entry(token.clone())
                .or_default()
                .push(DetectionBox {
                    sample_token: token,
                    translation: [x, y, 0.8],
                    size: [1.9, 4.6, 1.6],
                    rotation: DetectionBox::rotation_from_yaw(yaw),
                    velocity: [2.0, -1.0],
                    detection_name: VEHICLE.into(),
                    detection_score: -1.0,
                    attribute_name: String::new(),
                    track_id: Some(format!("t{i}")),
                    num_pts: Some(50),
                    category: None,
                    heading_source: None,
                });
        }
        f
    }

    #[test]
    fn eval_of_gt_against_itself_gives_map_one_and_zero_errors() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.json");
        gt_file().write(&gt).unwrap();
        let r = evaluate_files(&gt, &gt, 50.0).unwrap();
        assert!((r.map - 1.0).abs() < 1e-12, "mAP {}", r.map);
        assert_eq!((r.ate_m, r.ase, r.aoe_rad, r.ave_mps), (0.0, 0.0, 0.0, 0.0));
        assert_eq!(r.n_gt, 3, "the box at 70 m is out of range");
        assert_eq!((r.recall_bev_iou03, r.recall_3d_iou03), (1.0, 1.0));
        let json: serde_json::Value = serde_json::from_str(&render(&r, true).unwrap()).unwrap();
        assert!((json["mAP"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert!((json["NDS_no_attr"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert!((json["NDS"].as_f64().unwrap() - 0.9).abs() < 1e-12);
        assert!(json["AP"]["4.0"].is_number());
        assert!(render(&r, false).unwrap().contains("mAP"));
    }

    #[test]
    fn range_argument_changes_what_counts() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.json");
        gt_file().write(&gt).unwrap();
        assert_eq!(evaluate_files(&gt, &gt, 100.0).unwrap().n_gt, 4);
        assert_eq!(evaluate_files(&gt, &gt, 10.0).unwrap().n_gt, 1);
        assert!(evaluate_files(&gt, &gt, -1.0).is_err());
    }

    /// GT plus a prediction file with a box filed under another sample's key.
    fn mismatched_pair(dir: &Path) -> (PathBuf, PathBuf) {
        let gt = dir.join("gt.json");
        gt_file().write(&gt).unwrap();
        let mut pred = gt_file();
        for boxes in pred.results.values_mut() {
            boxes.iter_mut().for_each(|b| b.detection_score = 1.0);
        }
        let mut stray = pred.results.values().next().unwrap()[0].clone();
        stray.sample_token = "42".into();
        pred.results.values_mut().last().unwrap().push(stray);
        let path = dir.join("mismatched_pred.json");
        pred.write(&path).unwrap();
        (gt, path)
    }

    #[test]
    fn mismatched_tokens_are_counted_and_strict_fails_naming_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = mismatched_pair(dir.path());
        let audit = check_tokens(&gt, &pred, false).unwrap();
        assert_eq!(
            (audit.pred_token_mismatch, audit.pred_boxes_not_in_gt),
            (1, 1)
        );
        let r = evaluate_files(&gt, &pred, 50.0).unwrap();
        let json: serde_json::Value = serde_json::from_str(&render(&r, true).unwrap()).unwrap();
        assert_eq!(json["n_pred_token_mismatch"], 1);
        assert_eq!(json["n_pred_boxes_not_in_gt"], 1);
        assert!(
            render(&r, false)
                .unwrap()
                .contains("1 prediction boxes under another key")
        );
        let err = format!("{:#}", check_tokens(&gt, &pred, true).unwrap_err());
        assert!(
            err.contains("--strict")
                && err.contains("sample_token 42")
                && err.contains("mismatched_pred.json"),
            "{err}"
        );
        let strict = Args {
            gt: gt.clone(),
            pred: pred.clone(),
            range_m: 50.0,
            json: true,
            mot: false,
            strict: true,
        };
        assert!(run(strict).is_err());
        // The GT against itself is clean, strict or not.
        assert!(check_tokens(&gt, &gt, true).unwrap().is_clean());
    }

    #[test]
    fn nan_in_predictions_is_named_with_its_position_and_file() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.json");
        gt_file().write(&gt).unwrap();
        let text = std::fs::read_to_string(&gt).unwrap();
        let at = text.find("\"velocity\": [").unwrap() + "\"velocity\": [".len();
        let pred = dir.path().join("nan_pred.json");
        std::fs::write(&pred, format!("{}NaN, {}", &text[..at], &text[at..])).unwrap();
        let err = format!("{:#}", evaluate_files(&gt, &pred, 50.0).unwrap_err());
        assert!(
            err.contains("NaN is not valid JSON at line") && err.contains("nan_pred.json"),
            "{err}"
        );
    }

    #[test]
    fn errors_name_the_bad_file() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.json");
        gt_file().write(&gt).unwrap();
        let bad = dir.path().join("broken_pred.json");
        std::fs::write(&bad, "{\"results\": 3}").unwrap();
        let err = format!("{:#}", evaluate_files(&gt, &bad, 50.0).unwrap_err());
        assert!(err.contains("broken_pred.json"), "{err}");
        let missing = dir.path().join("missing_gt.json");
        let err = format!("{:#}", evaluate_files(&missing, &gt, 50.0).unwrap_err());
        assert!(err.contains("missing_gt.json"), "{err}");
    }

    #[test]
    fn mot_of_gt_against_itself_is_perfect_and_missing_track_ids_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.json");
        gt_file().write(&gt).unwrap();
        // GT boxes score -1; as predictions they need a score above `min_score` (0).
        let mut scored = gt_file();
        for boxes in scored.results.values_mut() {
            boxes.iter_mut().for_each(|b| b.detection_score = 1.0);
        }
        let tracked = dir.path().join("tracked.json");
        scored.write(&tracked).unwrap();
        let m = evaluate_mot_files(&gt, &tracked, 50.0).unwrap();
        assert_eq!(m.mota, Some(1.0));
        assert_eq!((m.id_switches, m.fragmentations, m.num_gt), (0, 0, 3));
        let mut pred = scored;
        for boxes in pred.results.values_mut() {
            boxes.iter_mut().for_each(|b| b.track_id = None);
        }
        let untracked = dir.path().join("untracked.json");
        pred.write(&untracked).unwrap();
        let err = format!(
            "{:#}",
            evaluate_mot_files(&gt, &untracked, 50.0).unwrap_err()
        );
        assert!(
            err.contains("untracked.json") && err.contains("track_id"),
            "{err}"
        );
    }
}
