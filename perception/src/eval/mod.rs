//! nuScenes detection evaluation of the merged vehicle class, plus recall at rotated-box IoU.
//!
//! [`evaluate`] computes, for `detection_name == "car"` only (other classes are ignored on both
//! sides), exactly what nuscenes-devkit 1.2.0 computes for one class: AP at centre-distance
//! thresholds 0.5 / 1 / 2 / 4 m (101-point interpolation, min recall and min precision 0.1), the
//! TP errors ATE / ASE / AOE / AVE / AAE at 2 m, mAP and NDS. The golden test
//! `tests/eval_golden.rs` holds it to the devkit's own numbers (1e-6).
//!
//! Filters, as the devkit's `filter_eval_boxes` applies them to GT and predictions alike:
//! - range: BEV distance from the site origin `sqrt(x^2 + y^2)` strictly below `range_m` (the
//!   devkit measures from the ego vehicle with `ego_dist < class_range`; an RSU's "ego" is the
//!   site origin);
//! - boxes with `num_pts == Some(0)` are dropped (the devkit drops `num_pts == 0`; a missing
//!   count is the devkit's `-1`, kept).
//!
//! Ordering: predictions are concatenated by sample token in sorted order (the order of our JSON
//! files), then file order; they are matched by score descending, ties going to the *later*
//! prediction first (the devkit's `sorted((score, index))[::-1]`, which is deterministic: it does
//! not use numpy's unstable argsort). Predictions in samples without GT are false positives
//! (what the devkit's `accumulate` does; its `DetectionEval` would refuse such files).
//!
//! Sample tokens: a box is matched against the GT of its own `sample_token`. Boxes listed under
//! a key other than their `sample_token`, and predictions for samples the GT does not have, are
//! scored as the devkit scores them (false positives, or matched under their own token) but never
//! silently: [`audit_tokens`] counts them, [`EvalResult`] carries the counts (`n_*_token_mismatch`,
//! `n_pred_*_not_in_gt`) and [`table`] prints them.
//!
//! Beyond the devkit: recall and precision at BEV IoU 0.3 and recall at 3D IoU 0.3 (rotated
//! boxes, greedy one-to-one matching by the same score order, each prediction taking the
//! unmatched GT of its sample with the highest IoU), and BEV recall per GT length bucket.

pub use crate::geom::iou;
pub mod mot;

mod devkit;

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::geom::iou::RotatedBox;
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};

/// Settings of the evaluation; [`Default`] is the nuScenes detection config for one class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Class evaluated on both sides (`car`: every wheeled vehicle).
    pub class_name: String,
    /// Boxes count only when their BEV distance from the site origin is below this, metres.
    pub range_m: f64,
    /// Centre-distance matching thresholds for AP, metres.
    pub dist_ths_m: Vec<f64>,
    /// The threshold (one of `dist_ths_m`) at which TP errors are measured, metres.
    pub dist_th_tp_m: f64,
    /// Recalls up to this fraction are excluded from AP and TP errors.
    pub min_recall: f64,
    /// Precision below this fraction counts as 0 in AP.
    pub min_precision: f64,
    /// The devkit refuses files with more predictions than this in one sample.
    pub max_boxes_per_sample: usize,
    /// Weight of mAP in NDS.
    pub mean_ap_weight: f64,
    /// IoU threshold of the IoU-based recall and precision.
    pub iou_threshold: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            class_name: VEHICLE.to_string(),
            range_m: 50.0,
            dist_ths_m: vec![0.5, 1.0, 2.0, 4.0],
            dist_th_tp_m: 2.0,
            min_recall: 0.1,
            min_precision: 0.1,
            max_boxes_per_sample: 500,
            mean_ap_weight: 5.0,
            iou_threshold: 0.3,
        }
    }
}

/// Recall of one GT size bucket.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BucketRecall {
    /// In-range GT boxes in the bucket.
    pub n_gt: usize,
    /// Of those, matched at the IoU threshold.
    pub n_matched: usize,
    /// `n_matched / n_gt` (0 for an empty bucket).
    pub recall: f64,
}

/// Plain mean TP errors over the true positives (at the TP distance threshold) whose GT is a
/// moving vehicle (`vehicle.moving`): what temporal aggregation and scene flow change most. Not a
/// devkit metric (no recall-axis resampling).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MovingErrors {
    /// True positives on moving GT.
    pub n_tp: usize,
    /// Mean centre distance, metres.
    pub ate_m: f64,
    /// Mean scale error (1 - aligned 3D IoU).
    pub ase: f64,
    /// Mean orientation error, radians.
    pub aoe_rad: f64,
}

/// Everything [`evaluate`] measures; serialises to the DESIGN.md `rsu eval --json` keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Mean AP over the distance thresholds (fraction).
    #[serde(rename = "mAP")]
    pub map: f64,
    /// nuScenes detection score as the devkit computes it, with all five TP metrics.
    #[serde(rename = "NDS")]
    pub nds: f64,
    /// `(w * mAP + the four TP scores without AAE) / (w + 4)`.
    #[serde(rename = "NDS_no_attr")]
    pub nds_no_attr: f64,
    /// Mean translation error at the TP threshold, metres.
    #[serde(rename = "ATE")]
    pub ate_m: f64,
    /// Mean scale error (1 - aligned 3D IoU).
    #[serde(rename = "ASE")]
    pub ase: f64,
    /// Mean orientation error, radians.
    #[serde(rename = "AOE")]
    pub aoe_rad: f64,
    /// Mean velocity error, m/s.
    #[serde(rename = "AVE")]
    pub ave_mps: f64,
    /// Mean attribute error (1 - accuracy); 1 when the GT carries no attributes.
    #[serde(rename = "AAE")]
    pub aae: f64,
    /// AP per distance threshold, keyed by the threshold with one decimal ("0.5", "1.0", ...).
    #[serde(rename = "AP")]
    pub ap: BTreeMap<String, f64>,
    /// Fraction of in-range GT matched one-to-one at BEV IoU >= the IoU threshold.
    pub recall_bev_iou03: f64,
    /// Fraction of in-range GT matched one-to-one at 3D IoU >= the IoU threshold.
    pub recall_3d_iou03: f64,
    /// Fraction of in-range predictions matched at BEV IoU >= the IoU threshold.
    pub precision_bev_iou03: f64,
    /// BEV IoU recall per GT length bucket (`"l<5m"`, `"5m<=l<8m"`, `"l>=8m"`).
    pub recall_bev_iou03_by_length: BTreeMap<String, BucketRecall>,
    /// BEV IoU recall per GT point count (`num_pts`: `"pts<20"`, `"20<=pts<50"`,
    /// `"50<=pts<150"`, `"pts>=150"`; GT without a count is in none).
    #[serde(default)]
    pub recall_bev_iou03_by_points: BTreeMap<String, BucketRecall>,
    /// BEV IoU recall per GT range from the site origin (`"r<20m"`, `"20m<=r<40m"`, `"r>=40m"`).
    #[serde(default)]
    pub recall_bev_iou03_by_range: BTreeMap<String, BucketRecall>,
    /// BEV IoU recall per GT attribute (`"vehicle.moving"`, `"vehicle.parked"`,
    /// `"vehicle.stopped"`; GT without an attribute is in none).
    pub recall_bev_iou03_by_attribute: BTreeMap<String, BucketRecall>,
    /// BEV IoU recall per GT category (`category`: `"bus"`, `"tractor"`, ...; GT without one is in
    /// none).
    #[serde(default)]
    pub recall_bev_iou03_by_category: BTreeMap<String, BucketRecall>,
    /// The same over GT with at least 50 points (`num_pts`), the issue's bar for "should be found".
    #[serde(default)]
    pub recall_bev_iou03_by_category_min50pts: BTreeMap<String, BucketRecall>,
    /// In-range predictions not matched at BEV IoU >= the threshold, per GT sample (frame).
    #[serde(default)]
    pub false_boxes_bev_iou03_per_frame: f64,
    /// In-range GT boxes of the class.
    pub n_gt: usize,
    /// In-range predictions of the class.
    pub n_pred: usize,
    /// TP errors on moving GT only (plain means, see [`MovingErrors`]).
    #[serde(default)]
    pub moving: MovingErrors,
    /// The same on parked GT only (`vehicle.parked`: never moves in the recording), where the
    /// heading cannot come from motion.
    #[serde(default)]
    pub parked: MovingErrors,
    /// The same per prediction `heading_source` (`motion`, `shape`, `traffic`, `none`; boxes
    /// without one are left out): how far each source's headings can be trusted.
    #[serde(default)]
    pub by_heading_source: BTreeMap<String, MovingErrors>,
    /// GT boxes (any class) whose `sample_token` differs from the key they are listed under.
    #[serde(default)]
    pub n_gt_token_mismatch: usize,
    /// Prediction boxes (any class) whose `sample_token` differs from the key they are listed under.
    #[serde(default)]
    pub n_pred_token_mismatch: usize,
    /// Prediction samples (keys) the GT has no key for.
    #[serde(default)]
    pub n_pred_samples_not_in_gt: usize,
    /// Prediction boxes (any class) whose `sample_token` the GT has no key for: false positives
    /// whatever they contain.
    #[serde(default)]
    pub n_pred_boxes_not_in_gt: usize,
}

/// A sample token that makes the evaluation score boxes in a way the file probably did not mean.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenIssue {
    /// A box whose `sample_token` differs from the key it is listed under.
    #[error("{side} box {index} under sample key {key} has sample_token {sample_token}")]
    BoxUnderOtherKey {
        /// `gt` or `pred`.
        side: &'static str,
        /// The key the box is listed under.
        key: String,
        /// Index of the box under that key.
        index: usize,
        /// The box's own `sample_token`.
        sample_token: String,
    },
    /// A prediction sample the GT does not have.
    #[error("prediction sample {sample_token} is not in the ground truth")]
    PredSampleNotInGt {
        /// The prediction key.
        sample_token: String,
    },
    /// A prediction box whose own `sample_token` the GT does not have.
    #[error(
        "prediction box {index} under sample key {key} has sample_token {sample_token}, which is not in the ground truth"
    )]
    PredBoxNotInGt {
        /// The key the box is listed under.
        key: String,
        /// Index of the box under that key.
        index: usize,
        /// The box's own `sample_token`.
        sample_token: String,
    },
}

/// Counts of [`TokenIssue`]s in a GT / prediction pair, and the first one found (GT keys in sorted
/// order, then prediction keys in sorted order, boxes in file order).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TokenAudit {
    /// GT boxes whose `sample_token` differs from their key.
    pub gt_token_mismatch: usize,
    /// Prediction boxes whose `sample_token` differs from their key.
    pub pred_token_mismatch: usize,
    /// Prediction keys absent from the GT.
    pub pred_samples_not_in_gt: usize,
    /// Prediction boxes whose `sample_token` is absent from the GT.
    pub pred_boxes_not_in_gt: usize,
    /// The first issue, for a strict caller to report.
    pub first: Option<TokenIssue>,
}

impl TokenAudit {
    /// True when nothing was found.
    pub fn is_clean(&self) -> bool {
        self.first.is_none()
    }
}

/// Finds boxes listed under another sample's key and predictions for samples the GT lacks.
pub fn audit_tokens(gt: &DetectionFile, pred: &DetectionFile) -> TokenAudit {
    let mut a = TokenAudit::default();
    let note = |first: &mut Option<TokenIssue>, issue: TokenIssue| {
        if first.is_none() {
            *first = Some(issue);
        }
    };
    for (key, boxes) in &gt.results {
        for (index, b) in boxes.iter().enumerate() {
            if b.sample_token != *key {
                a.gt_token_mismatch += 1;
                let issue = TokenIssue::BoxUnderOtherKey {
                    side: "gt",
                    key: key.clone(),
                    index,
                    sample_token: b.sample_token.clone(),
                };
                note(&mut a.first, issue);
            }
        }
    }
    for (key, boxes) in &pred.results {
        if !gt.results.contains_key(key) {
            a.pred_samples_not_in_gt += 1;
            let issue = TokenIssue::PredSampleNotInGt {
                sample_token: key.clone(),
            };
            note(&mut a.first, issue);
        }
        for (index, b) in boxes.iter().enumerate() {
            if b.sample_token != *key {
                a.pred_token_mismatch += 1;
                let issue = TokenIssue::BoxUnderOtherKey {
                    side: "pred",
                    key: key.clone(),
                    index,
                    sample_token: b.sample_token.clone(),
                };
                note(&mut a.first, issue);
            }
            if !gt.results.contains_key(&b.sample_token) {
                a.pred_boxes_not_in_gt += 1;
                let issue = TokenIssue::PredBoxNotInGt {
                    key: key.clone(),
                    index,
                    sample_token: b.sample_token.clone(),
                };
                note(&mut a.first, issue);
            }
        }
    }
    a
}

/// Inputs the evaluator refuses, each naming the offending box.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// A box has a NaN or infinite number in a field the metrics use.
    #[error("{side} box {index} of sample {sample_token}: non-finite {field}")]
    NonFinite {
        /// `gt` or `pred`.
        side: &'static str,
        /// The sample.
        sample_token: String,
        /// Index of the box in its sample.
        index: usize,
        /// The field.
        field: &'static str,
    },
    /// A box has a zero or negative size (the devkit asserts sizes > 0).
    #[error("{side} box {index} of sample {sample_token}: size {size:?} must be > 0")]
    NonPositiveSize {
        /// `gt` or `pred`.
        side: &'static str,
        /// The sample.
        sample_token: String,
        /// Index of the box in its sample.
        index: usize,
        /// The size `[w, l, h]`.
        size: [f64; 3],
    },
    /// A sample has more predictions than the devkit accepts.
    #[error("sample {sample_token}: {count} predictions, at most {max} allowed")]
    TooManyBoxes {
        /// The sample.
        sample_token: String,
        /// Predictions in the sample.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// The configuration is inconsistent.
    #[error("invalid eval config: {0}")]
    Config(String),
}

/// GT length buckets of the per-size recall, `(name, upper bound exclusive)`.
const LENGTH_BUCKETS_M: [(&str, f64); 3] =
    [("l<5m", 5.0), ("5m<=l<8m", 8.0), ("l>=8m", f64::INFINITY)];
/// GT point-count buckets (`num_pts`; boxes without a count are left out of these).
const POINT_BUCKETS: [(&str, f64); 4] = [
    ("pts<20", 20.0),
    ("20<=pts<50", 50.0),
    ("50<=pts<150", 150.0),
    ("pts>=150", f64::INFINITY),
];
/// GT range buckets (BEV distance from the site origin).
const RANGE_BUCKETS_M: [(&str, f64); 3] = [
    ("r<20m", 20.0),
    ("20m<=r<40m", 40.0),
    ("r>=40m", f64::INFINITY),
];

/// A group of no GT yet.
const NO_GT: BucketRecall = BucketRecall {
    n_gt: 0,
    n_matched: 0,
    recall: 0.0,
};

/// BEV recall per group of the GT (`group(gt box)`; `None`: in no group), starting from `out`
/// (groups listed even when empty).
fn grouped_recall(
    gt_kept: &BTreeMap<&str, Vec<&DetectionBox>>,
    matched: &BTreeMap<String, Vec<bool>>,
    mut out: BTreeMap<String, BucketRecall>,
    group: impl Fn(&DetectionBox) -> Option<String>,
) -> BTreeMap<String, BucketRecall> {
    for (token, boxes) in gt_kept {
        for (gi, b) in boxes.iter().enumerate() {
            let Some(name) = group(b) else { continue };
            let bucket = out.entry(name).or_insert(NO_GT);
            bucket.n_gt += 1;
            if matched.get(*token).is_some_and(|f| f[gi]) {
                bucket.n_matched += 1;
            }
        }
    }
    for bucket in out.values_mut() {
        bucket.recall = fraction(bucket.n_matched, bucket.n_gt);
    }
    out
}

/// BEV recall per bucket of `key(gt box)` (`None`: the box is in no bucket).
fn bucket_recall(
    gt_kept: &BTreeMap<&str, Vec<&DetectionBox>>,
    matched: &BTreeMap<String, Vec<bool>>,
    buckets: &[(&str, f64)],
    key: impl Fn(&DetectionBox) -> Option<f64>,
) -> BTreeMap<String, BucketRecall> {
    let empty = buckets.iter().map(|(name, _)| (name.to_string(), NO_GT));
    grouped_recall(gt_kept, matched, empty.collect(), |b| {
        let v = key(b)?;
        let (name, _) = buckets.iter().find(|(_, upper)| v < *upper)?;
        Some(name.to_string())
    })
}

/// Recall of the GT grouped by its attribute name (GT without one is left out).
fn attribute_recall(
    gt_kept: &BTreeMap<&str, Vec<&DetectionBox>>,
    matched: &BTreeMap<String, Vec<bool>>,
) -> BTreeMap<String, BucketRecall> {
    grouped_recall(gt_kept, matched, BTreeMap::new(), |b| {
        (!b.attribute_name.is_empty()).then(|| b.attribute_name.clone())
    })
}

/// Recall of the GT with at least `min_pts` points (0: all, counted or not), grouped by category
/// (GT without one is left out).
fn category_recall(
    gt_kept: &BTreeMap<&str, Vec<&DetectionBox>>,
    matched: &BTreeMap<String, Vec<bool>>,
    min_pts: u32,
) -> BTreeMap<String, BucketRecall> {
    grouped_recall(gt_kept, matched, BTreeMap::new(), |b| {
        let enough = min_pts == 0 || b.num_pts.is_some_and(|n| n >= min_pts);
        b.category.clone().filter(|_| enough)
    })
}

fn check_box(side: &'static str, b: &DetectionBox, index: usize) -> Result<(), EvalError> {
    let non_finite = |field| EvalError::NonFinite {
        side,
        sample_token: b.sample_token.clone(),
        index,
        field,
    };
    if !b.translation.iter().all(|v| v.is_finite()) {
        return Err(non_finite("translation"));
    }
    if !b.size.iter().all(|v| v.is_finite()) {
        return Err(non_finite("size"));
    }
    if !b.rotation.iter().all(|v| v.is_finite()) {
        return Err(non_finite("rotation"));
    }
    if !b.velocity.iter().all(|v| v.is_finite()) {
        return Err(non_finite("velocity"));
    }
    if !b.detection_score.is_finite() {
        return Err(non_finite("detection_score"));
    }
    if !b.size.iter().all(|&v| v > 0.0) {
        return Err(EvalError::NonPositiveSize {
            side,
            sample_token: b.sample_token.clone(),
            index,
            size: b.size,
        });
    }
    Ok(())
}

/// Whether a box takes part: the class, in range (strictly), and not known to hold zero points.
fn keep(b: &DetectionBox, cfg: &EvalConfig) -> bool {
    let [x, y, _] = b.translation;
    b.detection_name == cfg.class_name
        && (x * x + y * y).sqrt() < cfg.range_m
        && b.num_pts != Some(0)
}

/// Greedy one-to-one matching by IoU; returns, per GT sample, which GT boxes were matched.
fn iou_matches(
    gt: &BTreeMap<&str, Vec<&DetectionBox>>,
    preds: &[&DetectionBox],
    threshold: f64,
    iou_fn: fn(&RotatedBox, &RotatedBox) -> f64,
) -> BTreeMap<String, Vec<bool>> {
    let gt_boxes: BTreeMap<&str, Vec<RotatedBox>> = gt
        .iter()
        .map(|(k, v)| {
            (
                *k,
                v.iter().map(|b| RotatedBox::from_detection(b)).collect(),
            )
        })
        .collect();
    let mut taken: BTreeMap<String, Vec<bool>> = gt
        .iter()
        .map(|(k, v)| (k.to_string(), vec![false; v.len()]))
        .collect();
    for ind in devkit::match_order(preds) {
        let pred = preds[ind];
        let token = pred.sample_token.as_str();
        let (Some(boxes), Some(flags)) = (gt_boxes.get(token), taken.get_mut(token)) else {
            continue;
        };
        let p = RotatedBox::from_detection(pred);
        let mut best: Option<(usize, f64)> = None;
        for (gi, g) in boxes.iter().enumerate() {
            if flags[gi] {
                continue;
            }
            let v = iou_fn(g, &p);
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((gi, v));
            }
        }
        if let Some((gi, v)) = best
            && v >= threshold
        {
            flags[gi] = true;
        }
    }
    taken
}

fn fraction(num: usize, den: usize) -> f64 {
    if den == 0 {
        0.0
    } else {
        num as f64 / den as f64
    }
}

/// Evaluates predictions against GT (see the module docs for the exact rules).
pub fn evaluate(
    gt: &DetectionFile,
    pred: &DetectionFile,
    cfg: &EvalConfig,
) -> Result<EvalResult, EvalError> {
    if cfg.dist_ths_m.is_empty() || !cfg.dist_ths_m.contains(&cfg.dist_th_tp_m) {
        return Err(EvalError::Config(format!(
            "dist_th_tp_m {} must be one of dist_ths_m {:?}",
            cfg.dist_th_tp_m, cfg.dist_ths_m
        )));
    }
    if !(0.0..1.0).contains(&cfg.min_precision) || !(0.0..=1.0).contains(&cfg.min_recall) {
        return Err(EvalError::Config(format!(
            "min_precision {} must be in [0, 1) and min_recall {} in [0, 1]",
            cfg.min_precision, cfg.min_recall
        )));
    }

    let mut gt_kept: BTreeMap<&str, Vec<&DetectionBox>> = BTreeMap::new();
    for (token, boxes) in &gt.results {
        let kept = gt_kept.entry(token.as_str()).or_default();
        for (i, b) in boxes.iter().enumerate() {
            if b.detection_name != cfg.class_name {
                continue;
            }
            check_box("gt", b, i)?;
            if keep(b, cfg) {
                kept.push(b);
            }
        }
    }
    let mut preds: Vec<&DetectionBox> = Vec::new();
    for (token, boxes) in &pred.results {
        if boxes.len() > cfg.max_boxes_per_sample {
            return Err(EvalError::TooManyBoxes {
                sample_token: token.clone(),
                count: boxes.len(),
                max: cfg.max_boxes_per_sample,
            });
        }
        for (i, b) in boxes.iter().enumerate() {
            if b.detection_name != cfg.class_name {
                continue;
            }
            check_box("pred", b, i)?;
            if keep(b, cfg) {
                preds.push(b);
            }
        }
    }
    // Boxes are matched within their own sample: a box filed under another key would be lost.
    let n_gt: usize = gt_kept.values().map(Vec::len).sum();
    let audit = audit_tokens(gt, pred);

    let mut ap = BTreeMap::new();
    let mut aps = Vec::with_capacity(cfg.dist_ths_m.len());
    let mut tp_md = None;
    for &th in &cfg.dist_ths_m {
        let md = devkit::accumulate(&gt_kept, &preds, th);
        let value = devkit::calc_ap(&md, cfg.min_recall, cfg.min_precision);
        aps.push(value);
        ap.insert(format!("{th:.1}"), value);
        if th == cfg.dist_th_tp_m {
            tp_md = Some(md);
        }
    }
    let map = devkit::np_mean(&aps);
    let md = tp_md.unwrap_or_else(devkit::MetricData::no_predictions);
    let tp = |errors: &[f64]| devkit::calc_tp(errors, &md, cfg.min_recall);
    let ate_m = tp(&md.trans_err);
    let ase = tp(&md.scale_err);
    let aoe_rad = tp(&md.orient_err);
    let ave_mps = tp(&md.vel_err);
    let aae = tp(&md.attr_err);
    let score = |e: f64| (1.0 - e).max(0.0);
    let four = score(ate_m) + score(ase) + score(aoe_rad) + score(ave_mps);
    let w = cfg.mean_ap_weight;
    let nds = (w * map + four + score(aae)) / (w + 5.0);
    let nds_no_attr = (w * map + four) / (w + 4.0);
    let means = |[n, t, s, o]: [f64; 4]| {
        if n > 0.0 {
            MovingErrors {
                n_tp: n as usize,
                ate_m: t / n,
                ase: s / n,
                aoe_rad: o / n,
            }
        } else {
            MovingErrors::default()
        }
    };
    let moving = means(md.moving_sums);
    let parked = means(md.parked_sums);
    let by_heading_source = md
        .by_heading_source
        .iter()
        .map(|(k, v)| (k.clone(), means(*v)))
        .collect();

    let bev = iou_matches(&gt_kept, &preds, cfg.iou_threshold, iou::bev_iou);
    let full = iou_matches(&gt_kept, &preds, cfg.iou_threshold, iou::iou_3d);
    let count = |m: &BTreeMap<String, Vec<bool>>| -> usize {
        m.values().map(|v| v.iter().filter(|&&t| t).count()).sum()
    };
    let n_bev = count(&bev);
    let by_length = bucket_recall(&gt_kept, &bev, &LENGTH_BUCKETS_M, |b| Some(b.size[1]));
    let by_points = bucket_recall(&gt_kept, &bev, &POINT_BUCKETS, |b| b.num_pts.map(f64::from));
    let by_range = bucket_recall(&gt_kept, &bev, &RANGE_BUCKETS_M, |b| {
        Some(b.translation[0].hypot(b.translation[1]))
    });
    let by_attribute = attribute_recall(&gt_kept, &bev);
    let by_category = category_recall(&gt_kept, &bev, 0);
    let by_category_50 = category_recall(&gt_kept, &bev, 50);
    // Frames: every GT sample (a sample without in-range GT still counts as a frame).
    let n_frames = gt.results.len();
    let n_false = preds.len() - n_bev; // one-to-one: a matched GT is a matched prediction

    Ok(EvalResult {
        map,
        nds,
        nds_no_attr,
        ate_m,
        ase,
        aoe_rad,
        ave_mps,
        aae,
        ap,
        recall_bev_iou03: fraction(n_bev, n_gt),
        recall_3d_iou03: fraction(count(&full), n_gt),
        precision_bev_iou03: fraction(n_bev, preds.len()),
        recall_bev_iou03_by_length: by_length,
        recall_bev_iou03_by_points: by_points,
        recall_bev_iou03_by_range: by_range,
        recall_bev_iou03_by_attribute: by_attribute,
        recall_bev_iou03_by_category: by_category,
        recall_bev_iou03_by_category_min50pts: by_category_50,
        false_boxes_bev_iou03_per_frame: if n_frames == 0 {
            0.0
        } else {
            n_false as f64 / n_frames as f64
        },
        n_gt,
        n_pred: preds.len(),
        moving,
        parked,
        by_heading_source,
        n_gt_token_mismatch: audit.gt_token_mismatch,
        n_pred_token_mismatch: audit.pred_token_mismatch,
        n_pred_samples_not_in_gt: audit.pred_samples_not_in_gt,
        n_pred_boxes_not_in_gt: audit.pred_boxes_not_in_gt,
    })
}

/// A human-readable table of a result (percentages for fractions, units for errors).
pub fn table(r: &EvalResult) -> String {
    let mut s = String::new();
    let pct = |v: f64| format!("{:6.2} %", 100.0 * v);
    let _ = writeln!(
        s,
        "nuScenes detection metrics (class car)   GT {}  predictions {}",
        r.n_gt, r.n_pred
    );
    let _ = writeln!(s, "  mAP           {}", pct(r.map));
    let _ = writeln!(s, "  NDS           {}   (devkit, AAE included)", pct(r.nds));
    let _ = writeln!(s, "  NDS_no_attr   {}", pct(r.nds_no_attr));
    for (th, ap) in &r.ap {
        let _ = writeln!(s, "  AP @ {th:>3} m    {}", pct(*ap));
    }
    let _ = writeln!(s, "  ATE           {:8.4} m", r.ate_m);
    let _ = writeln!(s, "  ASE           {:8.4}   (1 - IoU)", r.ase);
    let _ = writeln!(s, "  AOE           {:8.4} rad", r.aoe_rad);
    let _ = writeln!(s, "  AVE           {:8.4} m/s", r.ave_mps);
    let _ = writeln!(s, "  AAE           {:8.4}   (1 - acc)", r.aae);
    let _ = writeln!(s, "  recall BEV IoU 0.3    {}", pct(r.recall_bev_iou03));
    let _ = writeln!(s, "  recall 3D IoU 0.3     {}", pct(r.recall_3d_iou03));
    let _ = writeln!(s, "  precision BEV IoU 0.3 {}", pct(r.precision_bev_iou03));
    let buckets = LENGTH_BUCKETS_M
        .iter()
        .filter_map(|(name, _)| r.recall_bev_iou03_by_length.get(*name).map(|b| (name, b)));
    for (name, b) in buckets {
        let _ = writeln!(
            s,
            "    recall BEV {name:<9} {}  ({} / {})",
            pct(b.recall),
            b.n_matched,
            b.n_gt
        );
    }
    let points: Vec<&str> = POINT_BUCKETS.iter().map(|(n, _)| *n).collect();
    let ranges: Vec<&str> = RANGE_BUCKETS_M.iter().map(|(n, _)| *n).collect();
    let attributes: Vec<&str> = r
        .recall_bev_iou03_by_attribute
        .keys()
        .map(String::as_str)
        .collect();
    for (title, buckets, order) in [
        ("points", &r.recall_bev_iou03_by_points, points),
        ("range", &r.recall_bev_iou03_by_range, ranges),
        ("attribute", &r.recall_bev_iou03_by_attribute, attributes),
    ] {
        let row: Vec<String> = order
            .iter()
            .filter_map(|name| buckets.get(*name).map(|b| (name, b)))
            .filter(|(_, b)| b.n_gt > 0)
            .map(|(name, b)| format!("{name} {}/{}", b.n_matched, b.n_gt))
            .collect();
        if !row.is_empty() {
            let _ = writeln!(s, "    recall BEV by {title:<6} {}", row.join("  "));
        }
    }
    // Per category: all of it, and (in brackets) the part with at least 50 points.
    let row: Vec<String> = r
        .recall_bev_iou03_by_category
        .iter()
        .map(|(name, b)| {
            let b50 = r.recall_bev_iou03_by_category_min50pts.get(name);
            let (m50, n50) = b50.map_or((0, 0), |b| (b.n_matched, b.n_gt));
            format!("{name} {}/{} ({m50}/{n50})", b.n_matched, b.n_gt)
        })
        .collect();
    if !row.is_empty() {
        let _ = writeln!(
            s,
            "    recall BEV by category (>= 50 pts) {}",
            row.join("  ")
        );
    }
    let _ = writeln!(
        s,
        "  false boxes per frame (BEV IoU < 0.3) {:.2}",
        r.false_boxes_bev_iou03_per_frame
    );
    let m = &r.moving;
    let _ = writeln!(
        s,
        "  moving GT ({} TP): ATE {:.4} m  ASE {:.4}  AOE {:.4} rad   (plain means)",
        m.n_tp, m.ate_m, m.ase, m.aoe_rad
    );
    let p = &r.parked;
    let _ = writeln!(
        s,
        "  parked GT ({} TP): ATE {:.4} m  ASE {:.4}  AOE {:.4} rad   (plain means)",
        p.n_tp, p.ate_m, p.ase, p.aoe_rad
    );
    for (source, e) in &r.by_heading_source {
        let _ = writeln!(
            s,
            "  heading from {source:<8} ({} TP): ATE {:.4} m  ASE {:.4}  AOE {:.4} rad   (plain means)",
            e.n_tp, e.ate_m, e.ase, e.aoe_rad
        );
    }
    let _ = writeln!(
        s,
        "  sample tokens: {} GT / {} prediction boxes under another key; {} prediction samples ({} boxes) not in GT",
        r.n_gt_token_mismatch,
        r.n_pred_token_mismatch,
        r.n_pred_samples_not_in_gt,
        r.n_pred_boxes_not_in_gt
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(token: &str, x: f64, y: f64, yaw: f64, score: f64) -> DetectionBox {
        DetectionBox {
            sample_token: token.into(),
            translation: [x, y, 0.8],
            size: [1.9, 4.6, 1.6],
            rotation: DetectionBox::rotation_from_yaw(yaw),
            velocity: [1.0, -0.5],
            detection_name: VEHICLE.into(),
            detection_score: score,
            attribute_name: String::new(),
            track_id: None,
            num_pts: None,
            category: None,
            heading_source: None,
        }
    }

    fn file(boxes: Vec<DetectionBox>) -> DetectionFile {
        let mut f = DetectionFile::default();
        for b in boxes {
            f.results.entry(b.sample_token.clone()).or_default().push(b);
        }
        f
    }

    fn scene() -> DetectionFile {
        file(vec![
            car("100", 5.0, 3.0, 0.2, 1.0),
            car("100", -12.0, 7.0, 1.7, 1.0),
            car("200", 20.0, -4.0, -2.9, 1.0),
            car("200", 30.0, 30.0, 3.1, 1.0),
        ])
    }

    #[test]
    fn boxes_under_another_key_and_samples_missing_from_gt_are_counted() {
        let gt = scene();
        let mut pred = scene();
        // A box of sample 100 filed under 200, and a sample the GT never had.
        let moved = pred.results.get_mut("100").unwrap().remove(0);
        pred.results.get_mut("200").unwrap().push(moved);
        pred.results
            .entry("300".into())
            .or_default()
            .push(car("300", 1.0, 1.0, 0.0, 0.5));
        pred.results
            .entry("300".into())
            .or_default()
            .push(car("400", 2.0, 1.0, 0.0, 0.5));
        let a = audit_tokens(&gt, &pred);
        assert_eq!(
            (
                a.gt_token_mismatch,
                a.pred_token_mismatch,
                a.pred_samples_not_in_gt,
                a.pred_boxes_not_in_gt
            ),
            (0, 2, 1, 2)
        );
        assert_eq!(
            a.first,
            Some(TokenIssue::BoxUnderOtherKey {
                side: "pred",
                key: "200".into(),
                index: 2,
                sample_token: "100".into()
            })
        );
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        assert_eq!(
            (
                r.n_gt_token_mismatch,
                r.n_pred_token_mismatch,
                r.n_pred_samples_not_in_gt,
                r.n_pred_boxes_not_in_gt
            ),
            (0, 2, 1, 2)
        );
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["n_pred_token_mismatch"], 2);
        assert_eq!(json["n_pred_samples_not_in_gt"], 1);
        assert!(
            table(&r).contains("0 GT / 2 prediction boxes under another key; 1 prediction samples (2 boxes) not in GT"),
            "{}",
            table(&r)
        );
        // A clean pair reports zeros.
        assert!(audit_tokens(&gt, &gt).is_clean());
        assert_eq!(
            evaluate(&gt, &gt, &EvalConfig::default())
                .unwrap()
                .n_pred_token_mismatch,
            0
        );
    }

    #[test]
    fn gt_against_itself_gives_map_one_and_zero_errors() {
        let gt = scene();
        let r = evaluate(&gt, &gt, &EvalConfig::default()).unwrap();
        // 1 up to rounding: the devkit itself reports 1.0000000000000004 (numpy's pairwise mean).
        assert!((r.map - 1.0).abs() < 1e-12);
        assert!(r.ap.values().all(|&v| (v - 1.0).abs() < 1e-12));
        assert_eq!((r.ate_m, r.ase, r.aoe_rad, r.ave_mps), (0.0, 0.0, 0.0, 0.0));
        // No attributes in the GT: the devkit counts AAE as 1, so NDS = (5 + 4) / 10.
        assert_eq!(r.aae, 1.0);
        assert!((r.nds - 0.9).abs() < 1e-12);
        assert!((r.nds_no_attr - 1.0).abs() < 1e-12);
        assert_eq!(
            (r.recall_bev_iou03, r.recall_3d_iou03, r.precision_bev_iou03),
            (1.0, 1.0, 1.0)
        );
        assert_eq!((r.n_gt, r.n_pred), (4, 4));
    }

    #[test]
    fn no_predictions_give_zero_map_and_unit_errors() {
        let gt = scene();
        let r = evaluate(&gt, &DetectionFile::default(), &EvalConfig::default()).unwrap();
        assert_eq!(r.map, 0.0);
        assert_eq!(
            (r.ate_m, r.ase, r.aoe_rad, r.ave_mps, r.aae),
            (1.0, 1.0, 1.0, 1.0, 1.0)
        );
        assert_eq!(r.nds, 0.0);
        assert_eq!(r.recall_bev_iou03, 0.0);
        assert_eq!(r.n_pred, 0);
    }

    #[test]
    fn boxes_at_or_beyond_range_and_other_classes_are_ignored() {
        let mut gt = scene();
        let far = car("100", 50.0, 0.0, 0.0, 1.0); // exactly at range: excluded (strict, as devkit)
        let mut ped = car("100", 1.0, 1.0, 0.0, 1.0);
        ped.detection_name = "pedestrian".into();
        let mut empty = car("200", 2.0, 2.0, 0.0, 1.0);
        empty.num_pts = Some(0);
        gt.results.get_mut("100").unwrap().extend([far, ped]);
        gt.results.get_mut("200").unwrap().push(empty);
        let r = evaluate(&gt, &scene(), &EvalConfig::default()).unwrap();
        assert_eq!(r.n_gt, 4);
        assert!((r.map - 1.0).abs() < 1e-12);
    }

    #[test]
    fn shifted_prediction_counts_only_at_larger_thresholds() {
        let gt = file(vec![car("1", 0.0, 0.0, 0.0, 1.0)]);
        let pred = file(vec![car("1", 1.5, 0.0, 0.0, 0.9)]);
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        assert_eq!(r.ap["0.5"], 0.0);
        assert_eq!(r.ap["1.0"], 0.0);
        assert!((r.ap["2.0"] - 1.0).abs() < 1e-12);
        assert!((r.ap["4.0"] - 1.0).abs() < 1e-12);
        assert!((r.ate_m - 1.5).abs() < 1e-12);
        // 1.5 m shift of a 4.6 m car: BEV IoU = 3.1 / 6.1 > 0.3.
        assert_eq!(r.recall_bev_iou03, 1.0);
    }

    #[test]
    fn bev_recall_is_split_by_gt_length() {
        let mut truck = car("100", 15.0, -15.0, 0.4, 1.0);
        truck.size = [2.5, 9.0, 3.2];
        let mut gt = scene();
        gt.results.get_mut("100").unwrap().push(truck.clone());
        // Predict only the truck: recall 1 in the long bucket, 0 among the cars.
        let pred = file(vec![DetectionBox {
            detection_score: 0.8,
            ..truck
        }]);
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        let b = &r.recall_bev_iou03_by_length;
        assert_eq!(
            (b["l>=8m"].n_gt, b["l>=8m"].n_matched, b["l>=8m"].recall),
            (1, 1, 1.0)
        );
        assert_eq!((b["l<5m"].n_gt, b["l<5m"].n_matched), (4, 0));
        assert_eq!(b["5m<=l<8m"].n_gt, 0);
        assert!((r.recall_bev_iou03 - 0.2).abs() < 1e-12);
        assert_eq!(r.precision_bev_iou03, 1.0);
    }

    #[test]
    fn recall_is_split_by_points_and_range_and_false_boxes_are_counted_per_frame() {
        // GT ranges 5.8, 13.9, 20.4, 42.4 m; point counts 10, 60, unknown, 200.
        let mut gt = scene();
        for (b, n) in gt
            .results
            .values_mut()
            .flatten()
            .zip([Some(10), Some(60), None, Some(200)])
        {
            b.num_pts = n;
        }
        // Predict the two of sample 100 and one far-off false box in sample 200.
        let mut pred = file(vec![
            car("100", 5.0, 3.0, 0.2, 0.9),
            car("100", -12.0, 7.0, 1.7, 0.8),
            car("200", -30.0, -30.0, 0.0, 0.7),
        ]);
        pred.results.get_mut("200").unwrap()[0].translation = [-30.0, -30.0, 0.8];
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        let n = |m: &BTreeMap<String, BucketRecall>, k: &str| (m[k].n_matched, m[k].n_gt);
        let p = &r.recall_bev_iou03_by_points;
        assert_eq!(n(p, "pts<20"), (1, 1));
        assert_eq!(n(p, "50<=pts<150"), (1, 1));
        assert_eq!(n(p, "pts>=150"), (0, 1));
        assert_eq!(n(p, "20<=pts<50"), (0, 0));
        let g = &r.recall_bev_iou03_by_range;
        assert_eq!(n(g, "r<20m"), (2, 2));
        assert_eq!(n(g, "20m<=r<40m"), (0, 1));
        assert_eq!(n(g, "r>=40m"), (0, 1));
        // 3 in-range predictions, 2 matched, over 2 frames.
        assert!((r.false_boxes_bev_iou03_per_frame - 0.5).abs() < 1e-12);
        assert!(
            table(&r).contains("recall BEV by points pts<20 1/1"),
            "{}",
            table(&r)
        );
    }

    #[test]
    fn recall_is_split_by_category_over_all_gt_and_over_gt_with_50_points() {
        // Sample 100: a bus (60 points) and a tractor (10); sample 200: a tractor (200 points)
        // and a box of no category.
        let mut gt = scene();
        let marks = [
            (Some("bus"), Some(60)),
            (Some("tractor"), Some(10)),
            (Some("tractor"), Some(200)),
            (None, Some(300)),
        ];
        for (b, (c, n)) in gt.results.values_mut().flatten().zip(marks) {
            b.category = c.map(String::from);
            b.num_pts = n;
        }
        // Found: the bus and the sparse tractor of sample 100; the dense tractor missed.
        let pred = file(vec![
            car("100", 5.0, 3.0, 0.2, 0.9),
            car("100", -12.0, 7.0, 1.7, 0.8),
        ]);
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        let n = |m: &BTreeMap<String, BucketRecall>, k: &str| (m[k].n_matched, m[k].n_gt);
        let all = &r.recall_bev_iou03_by_category;
        assert_eq!(all.len(), 2, "{all:?}");
        assert_eq!(n(all, "bus"), (1, 1));
        assert_eq!(n(all, "tractor"), (1, 2));
        let dense = &r.recall_bev_iou03_by_category_min50pts;
        assert_eq!(n(dense, "bus"), (1, 1));
        assert_eq!(n(dense, "tractor"), (0, 1));
        assert!(
            table(&r).contains("bus 1/1 (1/1)  tractor 1/2 (0/1)"),
            "{}",
            table(&r)
        );
    }

    #[test]
    fn orientation_errors_are_split_by_the_predictions_heading_source() {
        let gt = scene();
        // Sample 100: one box from motion (right way), one from the traffic turned round;
        // sample 200: one with no source, one missed.
        let mut pred = file(vec![
            car("100", 5.0, 3.0, 0.2, 0.9),
            car("100", -12.0, 7.0, 1.7 + std::f64::consts::PI, 0.8),
            car("200", 20.0, -4.0, -2.9, 0.7),
        ]);
        for (b, source) in pred
            .results
            .values_mut()
            .flatten()
            .zip(["motion", "traffic"])
        {
            b.heading_source = Some(source.into());
        }
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        let h = &r.by_heading_source;
        assert_eq!(h.keys().collect::<Vec<_>>(), ["motion", "traffic"]);
        assert_eq!((h["motion"].n_tp, h["traffic"].n_tp), (1, 1));
        assert!(h["motion"].aoe_rad < 1e-9, "{:?}", h["motion"]);
        assert!(
            (h["traffic"].aoe_rad - std::f64::consts::PI).abs() < 1e-9,
            "{:?}",
            h["traffic"]
        );
        assert!(
            table(&r).contains("heading from traffic  (1 TP)"),
            "{}",
            table(&r)
        );
    }

    #[test]
    fn moving_and_parked_gt_get_their_own_tp_errors() {
        let mut gt = scene();
        let attrs = ["vehicle.moving", "vehicle.parked", "vehicle.parked", ""];
        for (b, a) in gt.results.values_mut().flatten().zip(attrs) {
            b.attribute_name = a.into();
        }
        // Every GT found; the parked ones reversed by pi (the modulo-pi heading error).
        let mut pred = gt.clone();
        for b in pred.results.values_mut().flatten() {
            b.detection_score = 0.9;
            if b.attribute_name == "vehicle.parked" {
                b.rotation = DetectionBox::rotation_from_yaw(b.yaw() + std::f64::consts::PI);
            }
        }
        let r = evaluate(&gt, &pred, &EvalConfig::default()).unwrap();
        assert_eq!((r.moving.n_tp, r.parked.n_tp), (1, 2));
        assert!(r.moving.aoe_rad < 1e-9, "{:?}", r.moving);
        assert!(
            (r.parked.aoe_rad - std::f64::consts::PI).abs() < 1e-6,
            "{:?}",
            r.parked
        );
        assert!(table(&r).contains("parked GT (2 TP)"), "{}", table(&r));
        // Recall by attribute: the GT without one is in no group.
        let by: Vec<(&str, usize, usize)> = r
            .recall_bev_iou03_by_attribute
            .iter()
            .map(|(k, b)| (k.as_str(), b.n_matched, b.n_gt))
            .collect();
        assert_eq!(by, [("vehicle.moving", 1, 1), ("vehicle.parked", 2, 2)]);
        assert!(
            table(&r).contains("recall BEV by attribute vehicle.moving 1/1  vehicle.parked 2/2"),
            "{}",
            table(&r)
        );
    }

    #[test]
    fn json_has_the_design_keys() {
        let gt = scene();
        let r = evaluate(&gt, &gt, &EvalConfig::default()).unwrap();
        let v = serde_json::to_value(&r).unwrap();
        for key in [
            "mAP",
            "NDS",
            "NDS_no_attr",
            "ATE",
            "ASE",
            "AOE",
            "AVE",
            "AP",
            "recall_bev_iou03",
            "recall_3d_iou03",
            "n_gt",
            "n_pred",
        ] {
            assert!(v.get(key).is_some(), "missing {key}");
        }
        let ap: Vec<&String> = v["AP"].as_object().unwrap().keys().collect();
        assert_eq!(ap, ["0.5", "1.0", "2.0", "4.0"]);
    }

    #[test]
    fn rejects_non_positive_size_and_too_many_boxes() {
        let mut bad = car("1", 0.0, 0.0, 0.0, 0.5);
        bad.size[2] = 0.0;
        let gt = scene();
        let err = evaluate(&gt, &file(vec![bad]), &EvalConfig::default()).unwrap_err();
        assert!(matches!(
            err,
            EvalError::NonPositiveSize { side: "pred", .. }
        ));
        let many = file((0..3).map(|i| car("1", i as f64, 0.0, 0.0, 0.5)).collect());
        let cfg = EvalConfig {
            max_boxes_per_sample: 2,
            ..EvalConfig::default()
        };
        assert!(matches!(
            evaluate(&gt, &many, &cfg),
            Err(EvalError::TooManyBoxes { count: 3, .. })
        ));
    }

    #[test]
    fn table_lists_every_metric() {
        let gt = scene();
        let t = table(&evaluate(&gt, &gt, &EvalConfig::default()).unwrap());
        for needle in [
            "mAP",
            "NDS",
            "AP @ 0.5 m",
            "ATE",
            "AOE",
            "recall BEV IoU 0.3",
            "recall 3D",
        ] {
            assert!(t.contains(needle), "table lacks {needle}:\n{t}");
        }
    }
}
