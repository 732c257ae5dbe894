//! Which frames a human should label first: the ones the detector is least sure of and where it
//! disagrees most with the discovered labels, spread over the recordings (neighbouring frames of
//! a 10 Hz recording are nearly the same, so the most uncertain frames would otherwise come in
//! runs that teach one thing several times).

use crate::calibrate::match_frame;
use crate::{Detection, TrainBox};

/// Detections at least this confident count as the detector saying "a vehicle is here" when
/// comparing with the labels.
pub const CONFIDENT_SCORE: f32 = 0.5;
/// A label counts as found by the detector when a detection of at least this score matches it.
pub const FOUND_SCORE: f32 = 0.3;

/// How unsure the detector is about one frame: each detection adds `1 - |2 s - 1|` (1 at score
/// 0.5, 0 at 0 or 1); with the frame's labels, each confident detection (score >=
/// [`CONFIDENT_SCORE`]) no label matches and each label no detection of score >= [`FOUND_SCORE`]
/// matches adds 1 (matching: [`match_frame`], centres within 2 m).
pub fn uncertainty(detections: &[Detection], labels: Option<&[TrainBox]>) -> f64 {
    let borderline: f64 = detections
        .iter()
        .map(|d| 1.0 - f64::from((2.0 * d.score - 1.0).abs()))
        .sum();
    let Some(labels) = labels else {
        return borderline;
    };
    let confident: Vec<Detection> = detections
        .iter()
        .filter(|d| d.score >= FOUND_SCORE)
        .copied()
        .collect();
    let matches = match_frame(&confident, labels);
    let unmatched_confident = matches
        .iter()
        .filter(|(s, m)| !m && *s >= CONFIDENT_SCORE)
        .count();
    let found = matches.iter().filter(|(_, m)| *m).count();
    borderline + (unmatched_confident + labels.len().saturating_sub(found)) as f64
}

/// A frame a selection may pick: its recording, its index in it, its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// The recording.
    pub bag: usize,
    /// The frame's index in its recording.
    pub frame: usize,
    /// [`uncertainty`].
    pub uncertainty: f64,
}

/// The `n` most uncertain candidates, no two of one recording closer than `min_gap` frames
/// (when fewer qualify, the gap is halved until `n` are found or every candidate is taken).
/// Ties go to the earlier recording and frame. Returned in recording and frame order.
pub fn least_confident(candidates: &[Candidate], n: usize, min_gap: usize) -> Vec<Candidate> {
    let mut order: Vec<&Candidate> = candidates.iter().collect();
    order.sort_by(|a, b| {
        b.uncertainty
            .total_cmp(&a.uncertainty)
            .then(a.bag.cmp(&b.bag))
            .then(a.frame.cmp(&b.frame))
    });
    let n = n.min(candidates.len());
    let mut picked: Vec<Candidate> = Vec::with_capacity(n);
    let mut gap = min_gap;
    loop {
        for c in &order {
            if picked.len() == n {
                break;
            }
            let clear = picked
                .iter()
                .all(|p| p.bag != c.bag || p.frame.abs_diff(c.frame) >= gap.max(1));
            if clear {
                picked.push(**c);
            }
        }
        if picked.len() == n || gap <= 1 {
            break;
        }
        gap /= 2;
    }
    picked.sort_by_key(|c| (c.bag, c.frame));
    picked
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f32, score: f32) -> Detection {
        Detection {
            center_m: [x, 0.0, 0.8],
            size_m: [4.5, 1.8, 1.6],
            yaw_rad: 0.0,
            velocity_mps: [0.0, 0.0],
            score,
        }
    }

    fn label(x: f32) -> TrainBox {
        TrainBox {
            center_m: [x, 0.0, 0.8],
            size_m: [4.5, 1.8, 1.6],
            yaw_rad: 0.0,
            velocity_mps: [0.0, 0.0],
        }
    }

    #[test]
    fn borderline_scores_and_disagreement_make_a_frame_uncertain() {
        let sure = [det(0.0, 0.99), det(10.0, 0.02)];
        assert!(uncertainty(&sure, None) < 0.1);
        assert!((uncertainty(&[det(0.0, 0.5)], None) - 1.0).abs() < 1e-6);
        // Agreeing with the labels adds nothing; a missed label and a confident box no label
        // has add one each.
        let labels = [label(0.0)];
        assert!(uncertainty(&sure, Some(&labels)) < 0.1);
        let missed = [label(0.0), label(20.0)];
        assert!((uncertainty(&sure, Some(&missed)) - uncertainty(&sure, None) - 1.0).abs() < 1e-6);
        let extra = [det(0.0, 0.99), det(30.0, 0.9)];
        let u = uncertainty(&extra, Some(&labels));
        assert!((u - uncertainty(&extra, None) - 1.0).abs() < 1e-6, "{u}");
    }

    #[test]
    fn picks_the_most_uncertain_frames_spread_apart() {
        // One recording whose frames 10..=14 are very uncertain, another with one peak.
        let mut c: Vec<Candidate> = (0..50)
            .map(|f| Candidate {
                bag: 0,
                frame: f,
                uncertainty: if (10..=14).contains(&f) {
                    5.0
                } else {
                    0.1 * f as f64 / 50.0
                },
            })
            .collect();
        c.extend((0..50).map(|f| Candidate {
            bag: 1,
            frame: f,
            uncertainty: if f == 30 { 4.0 } else { 0.0 },
        }));
        let picked = least_confident(&c, 3, 10);
        let at: Vec<(usize, usize)> = picked.iter().map(|p| (p.bag, p.frame)).collect();
        // Frame 10 of the run, then bag 1's peak, then the most uncertain frame 10 away from
        // 10 (frame 49's drift is the largest of the rest in bag 0).
        assert_eq!(at, vec![(0, 10), (0, 49), (1, 30)]);
        // Asking for more than the gap allows halves it until enough are found.
        assert_eq!(least_confident(&c, 100, 10).len(), 100);
        assert_eq!(least_confident(&c, 500, 10).len(), 100);
    }
}
