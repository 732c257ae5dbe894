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
/// Equally uncertain frames (typically the many a confident detector scores 0) are taken in a
/// low-discrepancy order over the recordings and their frames ([`spread_key`]), so they come
/// spread over every recording rather than from the first one's start. Returned in recording
/// and frame order.
pub fn least_confident(candidates: &[Candidate], n: usize, min_gap: usize) -> Vec<Candidate> {
    let mut order: Vec<&Candidate> = candidates.iter().collect();
    order.sort_by(|a, b| {
        b.uncertainty
            .total_cmp(&a.uncertainty)
            .then(spread_key(a).total_cmp(&spread_key(b)))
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

/// A tie-break that visits frames in a golden-ratio (Weyl) sequence: consecutive keys are far
/// apart, so taking ties in key order covers every recording evenly.
fn spread_key(c: &Candidate) -> f64 {
    const GOLDEN: f64 = 0.618_033_988_749_894_9;
    // Recordings interleaved by a large odd stride, so bag 1's frame 0 is not next to bag 0's.
    let k = (c.bag as f64) * 7919.0 + c.frame as f64;
    (k * GOLDEN).fract()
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
        // One frame of the run (ties: any of 10..=14), bag 1's peak, then the most uncertain
        // frame 10 or more away from the first (frame 49's drift is the largest of the rest).
        assert_eq!(at.len(), 3);
        assert!(at[0].0 == 0 && (10..=14).contains(&at[0].1), "{at:?}");
        assert_eq!(at[1..], [(0, 49), (1, 30)]);
        // Ties (no uncertainty anywhere) are spread over both recordings and their whole length.
        let flat: Vec<Candidate> = (0..2)
            .flat_map(|bag| {
                (0..100).map(move |frame| Candidate {
                    bag,
                    frame,
                    uncertainty: 0.0,
                })
            })
            .collect();
        let picked = least_confident(&flat, 10, 5);
        for bag in 0..2 {
            let frames: Vec<usize> = picked
                .iter()
                .filter(|p| p.bag == bag)
                .map(|p| p.frame)
                .collect();
            assert!((3..=7).contains(&frames.len()), "{picked:?}");
            assert!(
                frames[0] < 30 && *frames.last().unwrap_or(&0) > 70,
                "{frames:?}"
            );
        }
        // Asking for more than the gap allows halves it until enough are found.
        assert_eq!(least_confident(&c, 100, 10).len(), 100);
        assert_eq!(least_confident(&c, 500, 10).len(), 100);
    }
}
