//! The nuScenes detection metric, step for step as nuscenes-devkit 1.2.0 computes it
//! (`nuscenes/eval/detection/algo.py`: `accumulate`, `calc_ap`, `calc_tp`; `eval/common/utils.py`).
//!
//! Details that change results (each one, altered, makes the golden test fail): `numpy.interp`
//! picks the *last* sample point `xp[j] <= x`, which decides the value at duplicated recalls; the
//! match order is Python's `sorted((score, index))` reversed; matches need a distance strictly
//! below the threshold. Details kept for bit-identical numbers: the recall axis is
//! `numpy.linspace(0, 1, 101)` (`i * 0.01`, last element exactly 1) and means use numpy's
//! pairwise summation.

use std::collections::BTreeMap;

use crate::geom::iou::normalized_yaw;
use crate::labels::DetectionBox;

/// Number of points on the interpolated recall axis.
pub(crate) const NELEM: usize = 101;

/// The 101-point curves of one distance threshold (devkit `DetectionMetricData`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MetricData {
    /// Interpolated precision on the recall axis.
    pub precision: Vec<f64>,
    /// Interpolated confidence on the recall axis (0 beyond the maximum recall).
    pub confidence: Vec<f64>,
    /// Cumulative-mean translation error (m) on the recall axis.
    pub trans_err: Vec<f64>,
    /// Cumulative-mean velocity error (m/s).
    pub vel_err: Vec<f64>,
    /// Cumulative-mean scale error (1 - aligned IoU).
    pub scale_err: Vec<f64>,
    /// Cumulative-mean orientation error (rad).
    pub orient_err: Vec<f64>,
    /// Cumulative-mean attribute error (1 - accuracy).
    pub attr_err: Vec<f64>,
    /// Plain sums over the true positives whose GT is `vehicle.moving`: count, translation,
    /// scale and orientation errors (not the devkit's; for motion-specific comparisons).
    pub moving_sums: [f64; 4],
    /// The same sums over the true positives whose GT is `vehicle.parked`.
    pub parked_sums: [f64; 4],
    /// The same sums over the true positives of each prediction `heading_source`.
    pub by_heading_source: BTreeMap<String, [f64; 4]>,
}

impl MetricData {
    /// The curves of "nothing matched" (devkit `no_predictions`).
    pub(crate) fn no_predictions() -> Self {
        Self {
            precision: vec![0.0; NELEM],
            confidence: vec![0.0; NELEM],
            trans_err: vec![1.0; NELEM],
            vel_err: vec![1.0; NELEM],
            scale_err: vec![1.0; NELEM],
            orient_err: vec![1.0; NELEM],
            attr_err: vec![1.0; NELEM],
            moving_sums: [0.0; 4],
            parked_sums: [0.0; 4],
            by_heading_source: BTreeMap::new(),
        }
    }

    /// Index of the maximum achieved recall: the last non-zero confidence, else 0.
    fn max_recall_ind(&self) -> usize {
        self.confidence.iter().rposition(|&c| c != 0.0).unwrap_or(0)
    }
}

/// `numpy.linspace(0, 1, 101)`: `arange(101) * (1 / 100)`, the last element set to exactly 1.
pub(crate) fn recall_axis() -> Vec<f64> {
    let step = 1.0 / (NELEM - 1) as f64;
    let mut r: Vec<f64> = (0..NELEM).map(|i| i as f64 * step).collect();
    r[NELEM - 1] = 1.0;
    r
}

/// `numpy.interp(x, xp, fp, left, right)` for non-decreasing `xp`, as numpy's C code evaluates it:
/// `j` is the last index with `xp[j] <= x`; an exact hit or the last point returns `fp[j]`.
pub(crate) fn np_interp(x: &[f64], xp: &[f64], fp: &[f64], left: f64, right: f64) -> Vec<f64> {
    let n = xp.len();
    x.iter()
        .map(|&xv| {
            if xv.is_nan() || n == 0 {
                return f64::NAN;
            }
            if xv > xp[n - 1] {
                return right;
            }
            if xv < xp[0] {
                return left;
            }
            let j = xp.partition_point(|&v| v <= xv).saturating_sub(1);
            if j == n - 1 || xp[j] == xv {
                return fp[j];
            }
            let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
            let mut r = slope * (xv - xp[j]) + fp[j];
            if r.is_nan() {
                r = slope * (xv - xp[j + 1]) + fp[j + 1];
                if r.is_nan() && fp[j] == fp[j + 1] {
                    r = fp[j];
                }
            }
            r
        })
        .collect()
}

/// devkit `cummean`: NaN-aware cumulative mean; all-NaN input gives ones.
pub(crate) fn cummean(x: &[f64]) -> Vec<f64> {
    if x.iter().all(|v| v.is_nan()) {
        return vec![1.0; x.len()];
    }
    let mut sum = 0.0;
    let mut count = 0usize;
    x.iter()
        .map(|&v| {
            if !v.is_nan() {
                sum += v;
                count += 1;
            }
            if count == 0 { 0.0 } else { sum / count as f64 }
        })
        .collect()
}

/// devkit `center_distance`: xy distance between the centres.
pub(crate) fn center_distance(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    let dx = pred.translation[0] - gt.translation[0];
    let dy = pred.translation[1] - gt.translation[1];
    (dx * dx + dy * dy).sqrt()
}

fn velocity_l2(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    let dx = pred.velocity[0] - gt.velocity[0];
    let dy = pred.velocity[1] - gt.velocity[1];
    (dx * dx + dy * dy).sqrt()
}

/// devkit `scale_iou`: IoU of the two sizes with centres and rotations aligned.
fn scale_iou(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    let min = [
        gt.size[0].min(pred.size[0]),
        gt.size[1].min(pred.size[1]),
        gt.size[2].min(pred.size[2]),
    ];
    let vol_gt = gt.size[0] * gt.size[1] * gt.size[2];
    let vol_pred = pred.size[0] * pred.size[1] * pred.size[2];
    let inter = min[0] * min[1] * min[2];
    inter / (vol_gt + vol_pred - inter)
}

/// Python's float `%` for a positive divisor (result in `[0, period)`).
fn py_mod(x: f64, period: f64) -> f64 {
    let m = x % period;
    if m < 0.0 { m + period } else { m.abs() }
}

/// devkit `yaw_diff` with period 2 pi (every class but barrier): |angle from pred yaw to GT yaw|.
fn yaw_diff(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    let period = 2.0 * std::f64::consts::PI;
    let x = normalized_yaw(gt.rotation);
    let y = normalized_yaw(pred.rotation);
    let mut diff = py_mod(x - y + period / 2.0, period) - period / 2.0;
    if diff > std::f64::consts::PI {
        diff -= 2.0 * std::f64::consts::PI;
    }
    diff.abs()
}

/// devkit `attr_acc`: NaN when the GT has no attribute, else 1 for equal attributes.
fn attr_acc(gt: &DetectionBox, pred: &DetectionBox) -> f64 {
    if gt.attribute_name.is_empty() {
        f64::NAN
    } else if gt.attribute_name == pred.attribute_name {
        1.0
    } else {
        0.0
    }
}

/// Predictions in devkit match order: Python `sorted((score, index))` reversed, i.e. by score
/// descending and, among equal scores, the later prediction (in file order) first.
pub(crate) fn match_order(preds: &[&DetectionBox]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..preds.len()).collect();
    order.sort_by(|&a, &b| {
        preds[a]
            .detection_score
            .partial_cmp(&preds[b].detection_score)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    order.reverse();
    order
}

/// devkit `accumulate` for one class and one centre-distance threshold.
///
/// `gt` holds the (already filtered) GT boxes of the class per sample token, in file order;
/// `preds` the filtered predictions of the class, samples in token order then file order.
pub(crate) fn accumulate(
    gt: &BTreeMap<&str, Vec<&DetectionBox>>,
    preds: &[&DetectionBox],
    dist_th_m: f64,
) -> MetricData {
    let npos: usize = gt.values().map(Vec::len).sum();
    if npos == 0 {
        return MetricData::no_predictions();
    }
    let mut taken: BTreeMap<&str, Vec<bool>> =
        gt.iter().map(|(k, v)| (*k, vec![false; v.len()])).collect();

    let mut tp = Vec::with_capacity(preds.len());
    let mut fp = Vec::with_capacity(preds.len());
    let mut conf = Vec::with_capacity(preds.len());
    let mut trans = Vec::new();
    let mut vel = Vec::new();
    let mut scale = Vec::new();
    let mut orient = Vec::new();
    let mut attr = Vec::new();
    let mut match_conf = Vec::new();
    let mut moving_sums = [0.0; 4];
    let mut parked_sums = [0.0; 4];
    let mut by_heading_source: BTreeMap<String, [f64; 4]> = BTreeMap::new();

    for ind in match_order(preds) {
        let pred = preds[ind];
        let token = pred.sample_token.as_str();
        let mut min_dist = f64::INFINITY;
        let mut match_idx = None;
        if let (Some(boxes), Some(flags)) = (gt.get(token), taken.get(token)) {
            for (gi, g) in boxes.iter().enumerate() {
                if !flags[gi] {
                    let d = center_distance(g, pred);
                    if d < min_dist {
                        min_dist = d;
                        match_idx = Some(gi);
                    }
                }
            }
        }
        match match_idx {
            Some(gi) if min_dist < dist_th_m => {
                if let Some(flags) = taken.get_mut(token) {
                    flags[gi] = true;
                }
                tp.push(1.0);
                fp.push(0.0);
                conf.push(pred.detection_score);
                let g = gt[token][gi];
                trans.push(center_distance(g, pred));
                vel.push(velocity_l2(g, pred));
                scale.push(1.0 - scale_iou(g, pred));
                orient.push(yaw_diff(g, pred));
                attr.push(1.0 - attr_acc(g, pred));
                match_conf.push(pred.detection_score);
                let subset = match g.attribute_name.as_str() {
                    MOVING_ATTRIBUTE => Some(&mut moving_sums),
                    PARKED_ATTRIBUTE => Some(&mut parked_sums),
                    _ => None,
                };
                let source = pred
                    .heading_source
                    .as_ref()
                    .map(|k| by_heading_source.entry(k.clone()).or_default());
                for sums in subset.into_iter().chain(source) {
                    sums[0] += 1.0;
                    sums[1] += center_distance(g, pred);
                    sums[2] += 1.0 - scale_iou(g, pred);
                    sums[3] += yaw_diff(g, pred);
                }
            }
            _ => {
                tp.push(0.0);
                fp.push(1.0);
                conf.push(pred.detection_score);
            }
        }
    }
    if trans.is_empty() {
        return MetricData::no_predictions();
    }

    let cumsum = |v: &[f64]| -> Vec<f64> {
        let mut s = 0.0;
        v.iter()
            .map(|x| {
                s += x;
                s
            })
            .collect()
    };
    let tp = cumsum(&tp);
    let fp = cumsum(&fp);
    let prec: Vec<f64> = tp.iter().zip(&fp).map(|(t, f)| t / (f + t)).collect();
    let rec: Vec<f64> = tp.iter().map(|t| t / npos as f64).collect();

    let axis = recall_axis();
    let precision = np_interp(&axis, &rec, &prec, prec[0], 0.0);
    let confidence = np_interp(&axis, &rec, &conf, conf[0], 0.0);

    let conf_rev: Vec<f64> = confidence.iter().rev().copied().collect();
    let match_conf_rev: Vec<f64> = match_conf.iter().rev().copied().collect();
    let resample = |errors: &[f64]| -> Vec<f64> {
        let mean_rev: Vec<f64> = cummean(errors).into_iter().rev().collect();
        let left = mean_rev[0];
        let right = mean_rev[mean_rev.len() - 1];
        let mut out = np_interp(&conf_rev, &match_conf_rev, &mean_rev, left, right);
        out.reverse();
        out
    };
    MetricData {
        trans_err: resample(&trans),
        vel_err: resample(&vel),
        scale_err: resample(&scale),
        orient_err: resample(&orient),
        attr_err: resample(&attr),
        precision,
        confidence,
        moving_sums,
        parked_sums,
        by_heading_source,
    }
}

/// The nuScenes attribute of a moving vehicle.
pub(crate) const MOVING_ATTRIBUTE: &str = "vehicle.moving";
/// The nuScenes attribute of a parked vehicle (one that never moves in the recording).
pub(crate) const PARKED_ATTRIBUTE: &str = "vehicle.parked";

/// numpy's pairwise summation of a contiguous float64 array (what `np.mean` / `np.sum` use):
/// plain loop below 8 elements, 8 interleaved partial sums up to 128, halving above.
pub(crate) fn np_sum(a: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = a.len();
    if n < 8 {
        a.iter().fold(0.0, |acc, v| acc + v)
    } else if n <= BLOCK {
        let mut r = [0.0; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - n % 8 {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for v in &a[i..] {
            res += v;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        np_sum(&a[..n2]) + np_sum(&a[n2..])
    }
}

/// `np.mean` of a non-empty slice.
pub(crate) fn np_mean(a: &[f64]) -> f64 {
    (0.0 + np_sum(a)) / a.len() as f64
}

/// First recall index that counts: `round(100 * min_recall) + 1` (the min-recall bin is excluded).
fn first_index(min_recall: f64) -> usize {
    // Python's round() is half-to-even; 100 * min_recall is never a half-integer here.
    ((100.0 * min_recall).round().max(0.0) as usize + 1).min(NELEM)
}

/// devkit `calc_ap`: mean of `precision - min_precision` (clipped at 0) above the minimum recall,
/// normalised by `1 - min_precision`.
pub(crate) fn calc_ap(md: &MetricData, min_recall: f64, min_precision: f64) -> f64 {
    let tail = &md.precision[first_index(min_recall)..];
    if tail.is_empty() {
        return f64::NAN;
    }
    let clipped: Vec<f64> = tail.iter().map(|p| (p - min_precision).max(0.0)).collect();
    np_mean(&clipped) / (1.0 - min_precision)
}

/// devkit `calc_tp`: mean error from just above the minimum recall up to the maximum recall
/// achieved; 1 when the maximum recall does not exceed the minimum recall.
pub(crate) fn calc_tp(errors: &[f64], md: &MetricData, min_recall: f64) -> f64 {
    let first = first_index(min_recall);
    let last = md.max_recall_ind();
    if last < first {
        return 1.0;
    }
    np_mean(&errors[first..=last])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interp_takes_last_duplicate_and_linear_between() {
        let xp = [0.0, 0.5, 0.5, 1.0];
        let fp = [1.0, 2.0, 3.0, 5.0];
        let out = np_interp(&[-1.0, 0.25, 0.5, 0.75, 1.0, 2.0], &xp, &fp, -9.0, 9.0);
        assert_eq!(out, vec![-9.0, 1.5, 3.0, 4.0, 5.0, 9.0]);
    }

    #[test]
    fn recall_axis_is_numpy_linspace() {
        let axis = recall_axis();
        assert_eq!(axis.len(), 101);
        // numpy: 35 * 0.01 = 0.35000000000000003, not 35 / 100 = 0.35.
        assert_eq!(axis[35], 0.35000000000000003);
        assert_ne!(axis[35], 0.35);
        assert_eq!(axis[100], 1.0);
    }

    #[test]
    fn pairwise_sum_rounds_like_numpy() {
        // np.mean(np.full(90, 0.9)) == 0.9000000000000004 (a sequential sum gives another value).
        assert_eq!(np_mean(&[0.9; 90]), 0.9000000000000004);
        let a: Vec<f64> = (0..300).map(|i| 1.0 / (1.0 + i as f64)).collect();
        assert!((np_sum(&a) - a.iter().sum::<f64>()).abs() < 1e-12);
    }

    #[test]
    fn cummean_skips_nan_and_all_nan_gives_ones() {
        assert_eq!(cummean(&[f64::NAN, 2.0, 4.0]), vec![0.0, 2.0, 3.0]);
        assert_eq!(cummean(&[f64::NAN, f64::NAN]), vec![1.0, 1.0]);
    }

    #[test]
    fn yaw_diff_of_flipped_box_is_pi() {
        let mut a = DetectionBox {
            sample_token: "1".into(),
            translation: [0.0; 3],
            size: [2.0, 4.0, 1.5],
            rotation: DetectionBox::rotation_from_yaw(3.0),
            velocity: [0.0; 2],
            detection_name: "car".into(),
            detection_score: 1.0,
            attribute_name: String::new(),
            track_id: None,
            num_pts: None,
            category: None,
            heading_source: None,
        };
        let mut b = a.clone();
        b.rotation = DetectionBox::rotation_from_yaw(3.0 - std::f64::consts::PI);
        assert!((yaw_diff(&a, &b) - std::f64::consts::PI).abs() < 1e-9);
        a.rotation = DetectionBox::rotation_from_yaw(3.1);
        b.rotation = DetectionBox::rotation_from_yaw(-3.1);
        assert!((yaw_diff(&a, &b) - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-9);
    }

    #[test]
    fn ties_in_score_put_later_prediction_first() {
        let mk = |s: f64| DetectionBox {
            sample_token: "1".into(),
            translation: [0.0; 3],
            size: [1.0; 3],
            rotation: [1.0, 0.0, 0.0, 0.0],
            velocity: [0.0; 2],
            detection_name: "car".into(),
            detection_score: s,
            attribute_name: String::new(),
            track_id: None,
            num_pts: None,
            category: None,
            heading_source: None,
        };
        let boxes = [mk(0.5), mk(0.9), mk(0.5), mk(0.1)];
        let refs: Vec<&DetectionBox> = boxes.iter().collect();
        assert_eq!(match_order(&refs), vec![1, 2, 0, 3]);
    }
}
