//! Score calibration: the heatmap peak ranks boxes well but is not a probability. After training,
//! the detections on the held-out frames are matched to their labels and a logistic map of the
//! peak's logit (Platt scaling) is fitted, so a score of 0.7 means about 70 % of such boxes match a
//! label. Monotonic: the ranking, and so mAP, are unchanged.

use serde::{Deserialize, Serialize};

use crate::decode::Detection;
use crate::target::TrainBox;

/// A detection matches a label whose BEV centre is at most this far (metres; nuScenes' 2 m, the
/// middle of its four thresholds).
pub const MATCH_DISTANCE_M: f32 = 2.0;
/// Newton iterations of the fit (it converges in a handful).
const ITERATIONS: usize = 50;
/// L2 pull of (a, b) towards the identity map (1, 0), so a handful of samples cannot run away.
const RIDGE: f64 = 1e-3;
/// Fewer matched-or-not detections than this: no calibration (the identity).
pub const MIN_SAMPLES: usize = 20;

/// `score = sigmoid(a * logit(peak) + b)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Platt {
    /// Slope on the peak's logit.
    pub a: f64,
    /// Offset.
    pub b: f64,
    /// Detections it was fitted on.
    pub samples: usize,
    /// Of which matched a label.
    pub positives: usize,
}

fn logit(p: f32) -> f64 {
    let p = f64::from(p).clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Platt {
    /// The calibrated score of a heatmap peak.
    pub fn apply(&self, peak: f32) -> f32 {
        sigmoid(self.a * logit(peak) + self.b) as f32
    }

    /// The peak whose calibrated score is `score` (the map is increasing: a > 0).
    pub fn inverse(&self, score: f32) -> f32 {
        if score <= 0.0 {
            return 0.0;
        }
        sigmoid((logit(score) - self.b) / self.a) as f32
    }

    /// Fits the map to (peak, matched) pairs; `None` below [`MIN_SAMPLES`] or with only one outcome.
    pub fn fit(pairs: &[(f32, bool)]) -> Option<Self> {
        let positives = pairs.iter().filter(|p| p.1).count();
        if pairs.len() < MIN_SAMPLES || positives == 0 || positives == pairs.len() {
            return None;
        }
        let (mut a, mut b) = (1.0f64, 0.0f64);
        for _ in 0..ITERATIONS {
            // Gradient and Hessian of the negative log-likelihood plus the ridge.
            let (mut ga, mut gb) = (RIDGE * (a - 1.0), RIDGE * b);
            let (mut haa, mut hab, mut hbb) = (RIDGE, 0.0, RIDGE);
            for &(s, y) in pairs {
                let x = logit(s);
                let p = sigmoid(a * x + b);
                let r = p - if y { 1.0 } else { 0.0 };
                ga += r * x;
                gb += r;
                let w = p * (1.0 - p);
                haa += w * x * x;
                hab += w * x;
                hbb += w;
            }
            let det = haa * hbb - hab * hab;
            if det.abs() < 1e-12 {
                break;
            }
            let da = (hbb * ga - hab * gb) / det;
            let db = (haa * gb - hab * ga) / det;
            a -= da;
            b -= db;
            if da.abs() + db.abs() < 1e-9 {
                break;
            }
        }
        (a.is_finite() && b.is_finite() && a > 0.0).then_some(Self {
            a,
            b,
            samples: pairs.len(),
            positives,
        })
    }
}

/// (peak, matched) for each detection of one frame: detections, highest first, each take the
/// nearest unmatched label within [`MATCH_DISTANCE_M`].
pub fn match_frame(detections: &[Detection], labels: &[TrainBox]) -> Vec<(f32, bool)> {
    let mut order: Vec<&Detection> = detections.iter().collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut taken = vec![false; labels.len()];
    order
        .into_iter()
        .map(|d| {
            let best = labels
                .iter()
                .enumerate()
                .filter(|(i, _)| !taken[*i])
                .map(|(i, l)| {
                    let dist = (l.center_m[0] - d.center_m[0]).hypot(l.center_m[1] - d.center_m[1]);
                    (i, dist)
                })
                .filter(|(_, dist)| *dist <= MATCH_DISTANCE_M)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _)) = best {
                taken[i] = true;
            }
            (d.score, best.is_some())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const SEED: u64 = 3;

    #[test]
    fn recovers_a_known_logistic_map() {
        // Outcomes drawn with P(match) = sigmoid(2 logit(s) - 1).
        let mut rng = ChaCha8Rng::seed_from_u64(SEED);
        let pairs: Vec<(f32, bool)> = (0..20_000)
            .map(|_| {
                let s: f32 = rng.gen_range(0.02..0.98);
                let p = sigmoid(2.0 * logit(s) - 1.0);
                (s, rng.gen_bool(p))
            })
            .collect();
        let m = Platt::fit(&pairs).expect("fit");
        assert!((m.a - 2.0).abs() < 0.1 && (m.b + 1.0).abs() < 0.1, "{m:?}");
        assert!(m.apply(0.9) > m.apply(0.5), "monotonic");
        assert!((m.apply(m.inverse(0.3)) - 0.3).abs() < 1e-5);
    }

    #[test]
    fn refuses_too_few_or_one_sided_samples() {
        assert!(Platt::fit(&[(0.5, true); 100]).is_none());
        assert!(Platt::fit(&[(0.5, true), (0.4, false)]).is_none());
    }

    #[test]
    fn each_label_matches_one_detection_the_highest_first() {
        let det = |x: f32, score: f32| Detection {
            center_m: [x, 0.0, 0.0],
            size_m: [4.0, 2.0, 1.5],
            yaw_rad: 0.0,
            velocity_mps: [0.0, 0.0],
            score,
        };
        let label = TrainBox {
            center_m: [0.0, 0.0, 0.7],
            size_m: [4.0, 2.0, 1.5],
            yaw_rad: 0.0,
            velocity_mps: [0.0, 0.0],
        };
        let got = match_frame(&[det(0.5, 0.4), det(0.2, 0.9), det(9.0, 0.8)], &[label]);
        assert_eq!(got, vec![(0.9, true), (0.8, false), (0.4, false)]);
    }
}
