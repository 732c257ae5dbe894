//! CLEAR MOT tracking metrics (Bernardin & Stiefelhagen 2008) of the vehicle class over a sequence.
//!
//! Input: GT and predictions as nuScenes-format files ([`DetectionFile`]) whose boxes carry a
//! `track_id`; one sample token per frame, the frame's stamp in integer nanoseconds, so frames are
//! ordered by the token's numeric value (not its string order).
//!
//! Filters, on both sides: `detection_name == class_name`, BEV distance from the site origin
//! strictly below `range_m`; GT boxes with `num_pts == Some(0)` are ignored; predictions scoring
//! below `min_score` are ignored.
//!
//! Matching, frame by frame, by BEV centre distance (`sqrt(dx^2 + dy^2)`), a pair being admissible
//! when the distance is at most `dist_threshold_m` (2 m, the nuScenes tracking benchmark's):
//! 1. each GT track keeps the prediction it was last matched to (in any earlier frame) when that
//!    prediction is present and still admissible (the CLEAR MOT rule; py-motmetrics does the same);
//! 2. the remaining GT and predictions are matched by the optimal assignment that first maximises
//!    the number of admissible pairs, then minimises their summed distance.
//!
//! Counts: a match whose GT was last matched to a different prediction id is an ID switch; a GT
//! track that goes from tracked to missed and is tracked again later is a fragmentation (once per
//! such gap); unmatched GT are misses (FN), unmatched predictions false positives.
//! `MOTA = 1 - (FN + FP + IDS) / num_gt`, `MOTP` = mean distance of the matches, metres. A GT track
//! is mostly tracked when matched in at least 80 % of the frames it is present in (after the
//! filters), mostly lost below 20 %, partially tracked otherwise.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::geom::assign::min_cost_assignment;
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};

/// Settings of [`evaluate_mot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotConfig {
    /// Class evaluated on both sides (`car`: every wheeled vehicle).
    pub class_name: String,
    /// Boxes count only when their BEV distance from the site origin is below this, metres.
    pub range_m: f64,
    /// A GT and a prediction may match when their BEV centres are at most this far apart, metres.
    pub dist_threshold_m: f64,
    /// Predictions scoring below this are ignored.
    pub min_score: f64,
    /// Tracked fraction at or above which a GT track is mostly tracked.
    pub mostly_tracked_ratio: f64,
    /// Tracked fraction below which a GT track is mostly lost.
    pub mostly_lost_ratio: f64,
}

impl Default for MotConfig {
    fn default() -> Self {
        Self {
            class_name: VEHICLE.to_string(),
            range_m: 50.0,
            dist_threshold_m: 2.0,
            min_score: 0.0,
            mostly_tracked_ratio: 0.8,
            mostly_lost_ratio: 0.2,
        }
    }
}

/// CLEAR MOT metrics of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotResult {
    /// Multi-object tracking accuracy, `1 - (FN + FP + IDS) / num_gt` (can be negative); `None`
    /// without GT.
    pub mota: Option<f64>,
    /// Multi-object tracking precision: mean BEV centre distance of the matches, metres; `None`
    /// without matches.
    pub motp_m: Option<f64>,
    /// Matches whose GT track was last matched to another prediction track.
    pub id_switches: usize,
    /// Gaps in GT tracks: tracked, then missed, then tracked again.
    pub fragmentations: usize,
    /// GT tracks matched in at least `mostly_tracked_ratio` of their frames.
    pub mostly_tracked: usize,
    /// GT tracks neither mostly tracked nor mostly lost.
    pub partially_tracked: usize,
    /// GT tracks matched in less than `mostly_lost_ratio` of their frames.
    pub mostly_lost: usize,
    /// GT boxes counted (after the filters), summed over frames.
    pub num_gt: usize,
    /// Distinct GT track ids counted.
    pub num_gt_tracks: usize,
    /// Predicted boxes counted (after the filters), summed over frames.
    pub num_pred: usize,
    /// Distinct predicted track ids counted.
    pub num_pred_tracks: usize,
    /// Matched pairs, summed over frames.
    pub num_matches: usize,
    /// Unmatched predictions.
    pub false_positives: usize,
    /// Unmatched GT (misses).
    pub false_negatives: usize,
    /// Frames (sample tokens on either side).
    pub num_frames: usize,
}

/// Errors of [`evaluate_mot`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotError {
    /// A sample token is not an integer stamp.
    #[error("sample token {sample_token:?} is not an integer nanosecond stamp")]
    BadToken {
        /// The token.
        sample_token: String,
    },
    /// A counted box has no `track_id`.
    #[error("{side} box {index} of sample {sample_token} has no track_id")]
    MissingTrackId {
        /// `gt` or `pred`.
        side: &'static str,
        /// Its sample.
        sample_token: String,
        /// Its position in the sample's list.
        index: usize,
    },
    /// Two counted boxes of one frame share a `track_id`.
    #[error("{side} track_id {track_id:?} appears twice in sample {sample_token}")]
    DuplicateTrackId {
        /// `gt` or `pred`.
        side: &'static str,
        /// Its sample.
        sample_token: String,
        /// The id.
        track_id: String,
    },
    /// A setting is out of range.
    #[error("MOT config {key}: {reason}")]
    Config {
        /// The setting.
        key: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// A counted box of one frame: track id and BEV centre.
#[derive(Debug)]
struct Obj<'a> {
    id: &'a str,
    xy_m: [f64; 2],
}

#[derive(Debug, Default)]
struct GtTrackStats {
    present: usize,
    matched: usize,
    tracked_before: bool,
    /// Missed since it was last tracked.
    in_gap: bool,
}

fn frame_objects<'a>(
    side: &'static str,
    token: &str,
    boxes: &'a [DetectionBox],
    keep: impl Fn(&DetectionBox) -> bool,
) -> Result<Vec<Obj<'a>>, MotError> {
    let mut out: Vec<Obj<'a>> = Vec::new();
    for (index, b) in boxes.iter().enumerate() {
        if !keep(b) {
            continue;
        }
        let Some(id) = b.track_id.as_deref() else {
            return Err(MotError::MissingTrackId {
                side,
                sample_token: token.to_string(),
                index,
            });
        };
        out.push(Obj {
            id,
            xy_m: [b.translation[0], b.translation[1]],
        });
    }
    out.sort_by(|a, b| a.id.cmp(b.id));
    if let Some(w) = out.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(MotError::DuplicateTrackId {
            side,
            sample_token: token.to_string(),
            track_id: w[0].id.to_string(),
        });
    }
    Ok(out)
}

fn distance_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Evaluates a tracking result against GT (see the module docs for the exact rules).
pub fn evaluate_mot(
    gt: &DetectionFile,
    pred: &DetectionFile,
    cfg: &MotConfig,
) -> Result<MotResult, MotError> {
    if !(cfg.dist_threshold_m.is_finite() && cfg.dist_threshold_m > 0.0) {
        return Err(MotError::Config {
            key: "dist_threshold_m",
            reason: "must be finite and positive",
        });
    }
    if !(cfg.mostly_lost_ratio <= cfg.mostly_tracked_ratio
        && (0.0..=1.0).contains(&cfg.mostly_lost_ratio)
        && (0.0..=1.0).contains(&cfg.mostly_tracked_ratio))
    {
        return Err(MotError::Config {
            key: "mostly_lost_ratio",
            reason: "ratios must be in [0, 1] with mostly_lost_ratio <= mostly_tracked_ratio",
        });
    }
    let in_range = |b: &DetectionBox| {
        b.detection_name == cfg.class_name && b.translation[0].hypot(b.translation[1]) < cfg.range_m
    };
    let keep_gt = |b: &DetectionBox| in_range(b) && b.num_pts != Some(0);
    let keep_pred = |b: &DetectionBox| in_range(b) && b.detection_score >= cfg.min_score;

    let mut frames: Vec<(i64, &str)> = Vec::new();
    for token in gt.results.keys().chain(pred.results.keys()) {
        let stamp: i64 = token.parse().map_err(|_| MotError::BadToken {
            sample_token: token.clone(),
        })?;
        frames.push((stamp, token.as_str()));
    }
    frames.sort_unstable();
    frames.dedup_by_key(|f| f.0);

    let thr = cfg.dist_threshold_m;
    let mut last_match: BTreeMap<&str, &str> = BTreeMap::new();
    let mut gt_stats: BTreeMap<&str, GtTrackStats> = BTreeMap::new();
    let mut pred_ids: BTreeSet<&str> = BTreeSet::new();
    let mut r = MotResult {
        mota: None,
        motp_m: None,
        id_switches: 0,
        fragmentations: 0,
        mostly_tracked: 0,
        partially_tracked: 0,
        mostly_lost: 0,
        num_gt: 0,
        num_gt_tracks: 0,
        num_pred: 0,
        num_pred_tracks: 0,
        num_matches: 0,
        false_positives: 0,
        false_negatives: 0,
        num_frames: frames.len(),
    };
    let mut distance_sum_m = 0.0;

    for &(_, token) in &frames {
        let g = match gt.results.get(token) {
            Some(boxes) => frame_objects("gt", token, boxes, keep_gt)?,
            None => Vec::new(),
        };
        let p = match pred.results.get(token) {
            Some(boxes) => frame_objects("pred", token, boxes, keep_pred)?,
            None => Vec::new(),
        };
        r.num_gt += g.len();
        r.num_pred += p.len();
        for o in &p {
            pred_ids.insert(o.id);
        }

        // 1. Keep earlier correspondences that are still admissible.
        let mut gt_match: Vec<Option<usize>> = vec![None; g.len()];
        let mut pred_taken = vec![false; p.len()];
        for (gi, o) in g.iter().enumerate() {
            let Some(&h) = last_match.get(o.id) else {
                continue;
            };
            if let Ok(pi) = p.binary_search_by(|q| q.id.cmp(h))
                && !pred_taken[pi]
                && distance_m(o.xy_m, p[pi].xy_m) <= thr
            {
                gt_match[gi] = Some(pi);
                pred_taken[pi] = true;
            }
        }
        // 2. Optimal assignment of the rest: most admissible pairs, then least distance.
        let free_g: Vec<usize> = (0..g.len()).filter(|&i| gt_match[i].is_none()).collect();
        let free_p: Vec<usize> = (0..p.len()).filter(|&j| !pred_taken[j]).collect();
        if !free_g.is_empty() && !free_p.is_empty() {
            let forbidden = thr * (free_g.len().min(free_p.len()) as f64 + 1.0) + 1.0;
            let mut cost = Vec::with_capacity(free_g.len() * free_p.len());
            for &gi in &free_g {
                for &pj in &free_p {
                    let d = distance_m(g[gi].xy_m, p[pj].xy_m);
                    cost.push(if d <= thr { d } else { forbidden });
                }
            }
            // Cannot fail: the shape is right and every cost is finite (a distance within the
            // threshold, or the finite `forbidden`).
            let assignment = min_cost_assignment(&cost, free_g.len(), free_p.len())
                .unwrap_or_else(|_| vec![None; free_g.len()]);
            for (a, m) in assignment.into_iter().enumerate() {
                if let Some(b) = m
                    && cost[a * free_p.len() + b] <= thr
                {
                    gt_match[free_g[a]] = Some(free_p[b]);
                    pred_taken[free_p[b]] = true;
                }
            }
        }

        // Counting.
        for (gi, o) in g.iter().enumerate() {
            let stats = gt_stats.entry(o.id).or_default();
            stats.present += 1;
            match gt_match[gi] {
                Some(pi) => {
                    let h = p[pi].id;
                    r.num_matches += 1;
                    distance_sum_m += distance_m(o.xy_m, p[pi].xy_m);
                    if last_match.get(o.id).is_some_and(|&prev| prev != h) {
                        r.id_switches += 1;
                    }
                    last_match.insert(o.id, h);
                    stats.matched += 1;
                    if stats.in_gap {
                        r.fragmentations += 1;
                        stats.in_gap = false;
                    }
                    stats.tracked_before = true;
                }
                None => {
                    r.false_negatives += 1;
                    if stats.tracked_before {
                        stats.in_gap = true;
                    }
                }
            }
        }
        r.false_positives += pred_taken.iter().filter(|&&t| !t).count();
    }

    for s in gt_stats.values() {
        let ratio = s.matched as f64 / s.present as f64;
        if ratio >= cfg.mostly_tracked_ratio {
            r.mostly_tracked += 1;
        } else if ratio < cfg.mostly_lost_ratio {
            r.mostly_lost += 1;
        } else {
            r.partially_tracked += 1;
        }
    }
    r.num_gt_tracks = gt_stats.len();
    r.num_pred_tracks = pred_ids.len();
    if r.num_gt > 0 {
        let errors = r.false_negatives + r.false_positives + r.id_switches;
        r.mota = Some(1.0 - errors as f64 / r.num_gt as f64);
    }
    if r.num_matches > 0 {
        r.motp_m = Some(distance_sum_m / r.num_matches as f64);
    }
    Ok(r)
}

/// A human-readable table of a result.
pub fn table(r: &MotResult) -> String {
    let opt = |v: Option<f64>, scale: f64, unit: &str| {
        v.map_or_else(
            || "     n/a".to_string(),
            |v| format!("{:8.2}{unit}", scale * v),
        )
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "CLEAR MOT (class car)   frames {}  GT {} in {} tracks  predictions {} in {} tracks",
        r.num_frames, r.num_gt, r.num_gt_tracks, r.num_pred, r.num_pred_tracks
    );
    let _ = writeln!(s, "  MOTA          {}", opt(r.mota, 100.0, " %"));
    let _ = writeln!(s, "  MOTP          {}", opt(r.motp_m, 1.0, " m"));
    let _ = writeln!(s, "  ID switches   {:8}", r.id_switches);
    let _ = writeln!(s, "  fragmentations{:8}", r.fragmentations);
    let _ = writeln!(s, "  FP            {:8}", r.false_positives);
    let _ = writeln!(s, "  FN            {:8}", r.false_negatives);
    let _ = writeln!(s, "  matches       {:8}", r.num_matches);
    let _ = writeln!(
        s,
        "  mostly tracked / partially / mostly lost   {} / {} / {}",
        r.mostly_tracked, r.partially_tracked, r.mostly_lost
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(token: &str, id: &str, x: f64, y: f64) -> DetectionBox {
        DetectionBox {
            sample_token: token.into(),
            translation: [x, y, 0.8],
            size: [1.9, 4.6, 1.6],
            rotation: DetectionBox::rotation_from_yaw(0.0),
            velocity: [0.0, 0.0],
            detection_name: VEHICLE.into(),
            detection_score: 0.9,
            attribute_name: String::new(),
            track_id: Some(id.into()),
            num_pts: None,
            category: None,
            heading_source: None,
        }
    }

    /// A file with every token of `tokens` present (possibly empty) plus the boxes.
    fn file(tokens: &[&str], boxes: Vec<DetectionBox>) -> DetectionFile {
        let mut f = DetectionFile::default();
        for t in tokens {
            f.results.entry(t.to_string()).or_default();
        }
        for b in boxes {
            f.results.entry(b.sample_token.clone()).or_default().push(b);
        }
        f
    }

    const TOKENS: [&str; 6] = ["100", "200", "300", "400", "500", "600"];

    fn eval(gt: &DetectionFile, pred: &DetectionFile) -> MotResult {
        evaluate_mot(gt, pred, &MotConfig::default()).unwrap()
    }

    #[test]
    fn perfect_tracking_gives_mota_one_and_no_errors() {
        let gt = file(
            &TOKENS,
            TOKENS
                .iter()
                .enumerate()
                .flat_map(|(k, t)| {
                    let x = k as f64;
                    [car(t, "a", x, 0.0), car(t, "b", -x, 10.0)]
                })
                .collect(),
        );
        let mut pred = gt.clone();
        for b in pred.results.values_mut().flatten() {
            b.track_id = b.track_id.as_ref().map(|id| format!("trk-{id}"));
            b.translation[0] += 0.3;
        }
        let r = eval(&gt, &pred);
        assert_eq!(r.mota, Some(1.0));
        assert!((r.motp_m.unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(
            (
                r.id_switches,
                r.fragmentations,
                r.false_positives,
                r.false_negatives
            ),
            (0, 0, 0, 0)
        );
        assert_eq!((r.num_gt, r.num_matches, r.num_frames), (12, 12, 6));
        assert_eq!(
            (r.mostly_tracked, r.partially_tracked, r.mostly_lost),
            (2, 0, 0)
        );
        assert_eq!((r.num_gt_tracks, r.num_pred_tracks), (2, 2));
    }

    #[test]
    fn id_change_counts_one_switch() {
        let gt = file(
            &TOKENS[..4],
            TOKENS[..4].iter().map(|t| car(t, "a", 0.0, 0.0)).collect(),
        );
        let pred = file(
            &TOKENS[..4],
            TOKENS[..4]
                .iter()
                .enumerate()
                .map(|(k, t)| car(t, if k < 2 { "p" } else { "q" }, 0.5, 0.0))
                .collect(),
        );
        let r = eval(&gt, &pred);
        assert_eq!((r.id_switches, r.fragmentations), (1, 0));
        assert_eq!(r.mota, Some(0.75));
        assert_eq!(r.mostly_tracked, 1);
    }

    #[test]
    fn swapped_ids_of_two_targets_count_two_switches() {
        let mut gt_boxes = Vec::new();
        let mut pred_boxes = Vec::new();
        for (k, t) in TOKENS[..4].iter().enumerate() {
            gt_boxes.extend([car(t, "a", 0.0, 0.0), car(t, "b", 10.0, 0.0)]);
            let (on_a, on_b) = if k < 2 { ("p", "q") } else { ("q", "p") };
            pred_boxes.extend([car(t, on_a, 0.2, 0.0), car(t, on_b, 10.2, 0.0)]);
        }
        let r = eval(
            &file(&TOKENS[..4], gt_boxes),
            &file(&TOKENS[..4], pred_boxes),
        );
        assert_eq!(r.id_switches, 2);
        assert_eq!(r.mota, Some(1.0 - 2.0 / 8.0));
    }

    #[test]
    fn gap_counts_one_fragmentation_and_trailing_miss_none() {
        // GT in all six frames; tracked in 0, 1, 4 (same id), missed in 2, 3 and 5.
        let gt = file(
            &TOKENS,
            TOKENS.iter().map(|t| car(t, "a", 0.0, 0.0)).collect(),
        );
        let pred = file(
            &TOKENS,
            [0, 1, 4]
                .iter()
                .map(|&k| car(TOKENS[k], "p", 0.0, 1.0))
                .collect(),
        );
        let r = eval(&gt, &pred);
        assert_eq!((r.fragmentations, r.id_switches), (1, 0));
        assert_eq!((r.false_negatives, r.false_positives), (3, 0));
        assert_eq!(r.mota, Some(0.5));
        // Tracked in half of its frames: partially tracked.
        assert_eq!(
            (r.mostly_tracked, r.partially_tracked, r.mostly_lost),
            (0, 1, 0)
        );
    }

    #[test]
    fn previous_match_is_kept_over_a_closer_new_prediction() {
        // Frame 1: p (1.5 m off) still within 2 m keeps its GT; q is closer but becomes an FP.
        let gt = file(
            &TOKENS[..2],
            vec![car("100", "a", 0.0, 0.0), car("200", "a", 0.0, 0.0)],
        );
        let pred = file(
            &TOKENS[..2],
            vec![
                car("100", "p", 0.5, 0.0),
                car("200", "p", 1.5, 0.0),
                car("200", "q", 0.1, 0.0),
            ],
        );
        let r = eval(&gt, &pred);
        assert_eq!((r.id_switches, r.false_positives, r.num_matches), (0, 1, 2));
        assert!((r.motp_m.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(r.mota, Some(0.5));
    }

    #[test]
    fn assignment_maximises_matches_before_distance() {
        // Nearest first would pair a-q (0.6 m) and leave b (only q within 2 m) unmatched; the
        // optimum pairs a-p and b-q (1.9 m each), two matches.
        let gt = file(
            &["100"],
            vec![car("100", "a", 0.0, 0.0), car("100", "b", 2.5, 0.0)],
        );
        let pred = file(
            &["100"],
            vec![car("100", "p", -1.9, 0.0), car("100", "q", 0.6, 0.0)],
        );
        let r = eval(&gt, &pred);
        assert_eq!(
            (r.num_matches, r.false_positives, r.false_negatives),
            (2, 0, 0)
        );
        assert!((r.motp_m.unwrap() - 1.9).abs() < 1e-12);
    }

    #[test]
    fn far_prediction_is_both_false_positive_and_miss() {
        let gt = file(&["100"], vec![car("100", "a", 0.0, 0.0)]);
        let pred = file(&["100"], vec![car("100", "p", 2.5, 0.0)]);
        let r = eval(&gt, &pred);
        assert_eq!(
            (r.false_positives, r.false_negatives, r.num_matches),
            (1, 1, 0)
        );
        assert_eq!(r.mota, Some(-1.0));
        assert_eq!(r.motp_m, None);
        assert_eq!(r.mostly_lost, 1);
    }

    #[test]
    fn range_class_score_and_empty_gt_filters_apply() {
        let mut ped = car("100", "ped", 5.0, 0.0);
        ped.detection_name = "pedestrian".into();
        let mut empty = car("100", "e", 10.0, 0.0);
        empty.num_pts = Some(0);
        let gt = file(
            &["100"],
            vec![
                car("100", "a", 0.0, 0.0),
                car("100", "far", 50.0, 0.0),
                ped,
                empty,
            ],
        );
        let mut low = car("100", "low", 20.0, 0.0);
        low.detection_score = 0.05;
        let pred = file(
            &["100"],
            vec![
                car("100", "p", 0.0, 0.5),
                car("100", "far", 0.0, 60.0),
                car("100", "e", 10.0, 0.0),
                low,
            ],
        );
        let cfg = MotConfig {
            min_score: 0.1,
            ..MotConfig::default()
        };
        let r = evaluate_mot(&gt, &pred, &cfg).unwrap();
        // GT: only "a". Predictions: "p" and "e" (the empty GT is ignored, not matched).
        assert_eq!((r.num_gt, r.num_pred), (1, 2));
        assert_eq!((r.num_matches, r.false_positives), (1, 1));
    }

    #[test]
    fn frames_are_ordered_by_stamp_not_by_string() {
        // Lexically "1000" < "1100" < "900"; by stamp 900 < 1000 < 1100. Tracked at 900 and 1100,
        // missed at 1000: one fragmentation (string order would give none).
        let tokens = ["900", "1000", "1100"];
        let gt = file(
            &tokens,
            tokens.iter().map(|t| car(t, "a", 0.0, 0.0)).collect(),
        );
        let pred = file(
            &tokens,
            vec![car("900", "p", 0.0, 0.0), car("1100", "p", 0.0, 0.0)],
        );
        assert_eq!(eval(&gt, &pred).fragmentations, 1);
    }

    #[test]
    fn rejects_missing_and_duplicate_track_ids_and_bad_tokens() {
        let gt = file(&["100"], vec![car("100", "a", 0.0, 0.0)]);
        let mut anon = car("100", "x", 0.0, 0.0);
        anon.track_id = None;
        assert!(matches!(
            evaluate_mot(&gt, &file(&["100"], vec![anon]), &MotConfig::default()),
            Err(MotError::MissingTrackId {
                side: "pred",
                index: 0,
                ..
            })
        ));
        let dup = file(
            &["100"],
            vec![car("100", "p", 0.0, 0.0), car("100", "p", 1.0, 0.0)],
        );
        assert!(matches!(
            evaluate_mot(&gt, &dup, &MotConfig::default()),
            Err(MotError::DuplicateTrackId { side: "pred", .. })
        ));
        let bad = file(&["frame-1"], Vec::new());
        assert!(matches!(
            evaluate_mot(&gt, &bad, &MotConfig::default()),
            Err(MotError::BadToken { .. })
        ));
    }

    #[test]
    fn table_lists_every_metric() {
        let gt = file(&["100"], vec![car("100", "a", 0.0, 0.0)]);
        let t = table(&eval(&gt, &gt));
        for needle in [
            "MOTA",
            "MOTP",
            "ID switches",
            "fragmentations",
            "FP",
            "FN",
            "mostly tracked",
        ] {
            assert!(t.contains(needle), "table lacks {needle}:\n{t}");
        }
        let none = table(&eval(&DetectionFile::default(), &DetectionFile::default()));
        assert!(none.contains("n/a"));
    }
}
