//! What the Cyclone DDS interop test reads and judges: the summaries the Python peers print
//! (`tests/python/ouster_peer.py`, `tests/python/objects_listener.py`), `rsu simulate`'s site and
//! ground truth, and the match of the tracked boxes that came back against that ground truth.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use serde::Deserialize;

/// Prefix of the Ouster peer's summary line.
pub const PEER_SUMMARY_PREFIX: &str = "PEER_SUMMARY ";
/// Prefix of the objects listener's summary line.
pub const LISTENER_SUMMARY_PREFIX: &str = "LISTENER_SUMMARY ";

/// The Ouster peer's summary (the keys the test reads).
#[derive(Debug, Clone, Deserialize)]
pub struct PeerSummary {
    /// Cloud topics, sorted.
    pub topics: Vec<String>,
    /// Clouds published per topic.
    pub published: BTreeMap<String, u32>,
    /// `/tf_static` messages published.
    pub tf_static_published: u32,
    /// Whether every topic's clouds are organised as the Ouster driver's (64 x 1024, 48-byte points).
    pub ouster_layout: bool,
    /// The organisation of each topic's first cloud, as the peer saw it.
    pub layouts: BTreeMap<String, serde_json::Value>,
    /// `(topic, bag stamp ns, published stamp ns)` of every cloud, in publishing order.
    pub frames: Vec<(String, i64, i64)>,
    /// How late the peer published against the bag's pace, ms (`p50`, `max`).
    pub lateness_ms: Option<BTreeMap<String, f64>>,
    /// `end` or `signal`.
    pub stopped_by: String,
}

impl PeerSummary {
    /// The bag stamp (ground-truth sample token) of every stamp the peer published a cloud with.
    ///
    /// A synchronized frame carries its first sensor's stamp (topics sorted by name), or the next
    /// sensor's when that cloud was lost (BestEffort), so any topic's stamp may come back.
    pub fn bag_stamp_of_live(&self) -> BTreeMap<i64, i64> {
        self.frames
            .iter()
            .map(|(_, bag_ns, live_ns)| (*live_ns, *bag_ns))
            .collect()
    }
}

/// One tracked box as the listener reports it.
#[derive(Debug, Clone, Deserialize)]
pub struct ListenedObject {
    /// Track id.
    pub track_id: u32,
    /// Box centre, site frame, metres.
    pub center: [f64; 3],
    /// Length, width, height, metres.
    pub size: [f64; 3],
}

/// The objects of one `/rsu/objects` frame.
#[derive(Debug, Clone, Deserialize)]
pub struct ListenedFrame {
    /// `header.stamp`, ns.
    pub stamp_ns: i64,
    /// `header.frame_id`.
    pub frame_id: String,
    /// The tracked boxes.
    pub objects: Vec<ListenedObject>,
}

/// The listener's marker cross-check against the objects frames.
#[derive(Debug, Clone, Deserialize)]
pub struct MarkerChecks {
    /// Marker arrays matched to the objects frame of their stamp.
    pub arrays_checked: u32,
    /// Non-empty marker arrays whose stamp is no objects frame received.
    pub arrays_without_objects_frame: u32,
    /// ADD CUBE markers with exactly the pose and size of their track's box.
    pub cube_match_box: u32,
    /// ADD CUBE markers without such a box.
    pub cube_mismatch: u32,
    /// DELETE markers of tracks absent from their frame.
    pub delete_of_ended_track: u32,
    /// DELETE markers of tracks still in their frame.
    pub delete_of_live_track: u32,
    /// The first problems, described.
    pub problems: Vec<String>,
}

/// The objects listener's summary (the keys the test reads).
#[derive(Debug, Clone, Deserialize)]
pub struct ListenerSummary {
    /// `/rsu/objects` frames received.
    pub frames: u32,
    /// Objects in each frame.
    pub objects_per_frame: Vec<u32>,
    /// Whether the frames' stamps strictly increase.
    pub stamps_increasing: bool,
    /// Distinct `header.frame_id`s.
    pub frame_ids: Vec<String>,
    /// Distinct track ids.
    pub track_ids: Vec<u32>,
    /// Malformed objects (non-finite, non-positive size, quaternion not the yaw, score out of 0..1).
    pub object_defect_count: u32,
    /// The first of them, described.
    pub object_defects: Vec<String>,
    /// Samples that did not deserialize.
    pub decode_error_count: u32,
    /// The first of them, described.
    pub decode_errors: Vec<String>,
    /// `/rsu/markers` arrays received.
    pub marker_arrays: u32,
    /// Markers per action name (`ADD`, `DELETE`, ...).
    pub markers_by_action: BTreeMap<String, u32>,
    /// ADD markers per type name (`CUBE`, `ARROW`, `TEXT_VIEW_FACING`, ...).
    pub added_markers_by_type: BTreeMap<String, u32>,
    /// TEXT_VIEW_FACING markers whose text starts with `#<their id> `.
    pub texts_naming_their_track: u32,
    /// The cross-check of markers against objects.
    pub marker_checks: MarkerChecks,
    /// The frames with their boxes (all of them with `--box-frames all`).
    pub boxes: Vec<ListenedFrame>,
    /// Writers matched at the end, per reader (`objects`, `markers`).
    pub matched_writers: BTreeMap<String, u32>,
    /// Samples Cyclone reports lost, per reader (`objects`, `markers`).
    pub samples_lost: BTreeMap<String, u32>,
    /// Samples Cyclone reports rejected, per reader.
    pub samples_rejected: BTreeMap<String, u32>,
    /// `frames`, `idle`, `timeout` or `signal`.
    pub stopped_by: String,
}

/// Parses a summary line's JSON.
pub fn parse_summary<T: serde::de::DeserializeOwned>(json: &str) -> anyhow::Result<T> {
    serde_json::from_str(json).with_context(|| {
        let head: String = json.chars().take(300).collect();
        format!("summary does not parse: {head}")
    })
}

/// The sensor topics of a site description (`rsu simulate`'s `site.yaml`), sorted.
pub fn site_sensor_topics(site_yaml: &Path) -> anyhow::Result<Vec<String>> {
    #[derive(Deserialize)]
    struct Site {
        sensors: Vec<Sensor>,
    }
    #[derive(Deserialize)]
    struct Sensor {
        topic: String,
    }
    let text = std::fs::read_to_string(site_yaml)
        .with_context(|| format!("reading {}", site_yaml.display()))?;
    let site: Site = serde_norway::from_str(&text)
        .with_context(|| format!("parsing {}", site_yaml.display()))?;
    let mut topics: Vec<String> = site.sensors.into_iter().map(|s| s.topic).collect();
    topics.sort();
    Ok(topics)
}

/// One ground-truth vehicle of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GtBox {
    /// Ground-truth track id.
    pub track_id: String,
    /// nuScenes detection name (`car` for every wheeled vehicle, `pedestrian`, ...).
    pub detection_name: String,
    /// Centre, site frame, metres.
    pub centre_m: [f64; 3],
    /// LiDAR points on the vehicle in that frame.
    pub num_pts: u32,
}

/// Ground truth (nuScenes detection-results JSON) per sample token (the frame's bag stamp, ns).
pub fn load_gt(path: &Path) -> anyhow::Result<BTreeMap<i64, Vec<GtBox>>> {
    #[derive(Deserialize)]
    struct File {
        results: BTreeMap<String, Vec<Entry>>,
    }
    #[derive(Deserialize)]
    struct Entry {
        translation: [f64; 3],
        detection_name: String,
        #[serde(default)]
        track_id: String,
        #[serde(default)]
        num_pts: u32,
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file: File =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    file.results
        .into_iter()
        .map(|(token, boxes)| {
            let stamp: i64 = token
                .parse()
                .with_context(|| format!("sample token {token:?} is not integer ns"))?;
            let boxes = boxes
                .into_iter()
                .map(|e| GtBox {
                    track_id: e.track_id,
                    detection_name: e.detection_name,
                    centre_m: e.translation,
                    num_pts: e.num_pts,
                })
                .collect();
            Ok((stamp, boxes))
        })
        .collect()
}

/// Which ground-truth vehicles count, and how close a box must be to find one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchRule {
    /// Vehicles farther than this from the site origin (BEV) are not counted, metres.
    pub range_m: f64,
    /// Vehicles with fewer LiDAR points in the frame are not counted (too little to discover).
    pub min_points: u32,
    /// A box whose centre is at most this far (BEV) from a vehicle's centre finds it, metres.
    pub max_centre_distance_m: f64,
}

/// Tracked boxes against ground truth over many frames.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MatchStats {
    /// Frames compared.
    pub frames: u32,
    /// Counted ground-truth vehicles, summed over the frames.
    pub gt_counted: u32,
    /// Of them, found by a box (one box finds one vehicle at most).
    pub gt_found: u32,
    /// Tracked boxes, summed over the frames.
    pub boxes: u32,
    /// Of them, within the distance of some ground-truth vehicle (counted or not).
    pub boxes_on_a_vehicle: u32,
}

impl MatchStats {
    /// `gt_found / gt_counted` (0 when nothing was counted).
    pub fn recall(&self) -> f64 {
        ratio(self.gt_found, self.gt_counted)
    }

    /// `boxes_on_a_vehicle / boxes` (0 when there were no boxes).
    pub fn precision(&self) -> f64 {
        ratio(self.boxes_on_a_vehicle, self.boxes)
    }

    fn add(&mut self, other: MatchStats) {
        self.frames += other.frames;
        self.gt_counted += other.gt_counted;
        self.gt_found += other.gt_found;
        self.boxes += other.boxes;
        self.boxes_on_a_vehicle += other.boxes_on_a_vehicle;
    }
}

fn ratio(a: u32, b: u32) -> f64 {
    if b == 0 {
        0.0
    } else {
        f64::from(a) / f64::from(b)
    }
}

fn bev_distance_m(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Matches one frame's box centres to its ground truth: greedy one-to-one on BEV centre distance
/// (closest pairs first, ties by index, so the result is deterministic).
pub fn match_frame(gt: &[GtBox], boxes: &[[f64; 3]], rule: &MatchRule) -> MatchStats {
    let counted: Vec<usize> = (0..gt.len())
        .filter(|&i| {
            gt[i].num_pts >= rule.min_points
                && gt[i].centre_m[0].hypot(gt[i].centre_m[1]) <= rule.range_m
        })
        .collect();
    let mut pairs: Vec<(f64, usize, usize)> = counted
        .iter()
        .flat_map(|&g| boxes.iter().enumerate().map(move |(b, c)| (g, b, c)))
        .map(|(g, b, c)| (bev_distance_m(&gt[g].centre_m, c), g, b))
        .filter(|(d, _, _)| *d <= rule.max_centre_distance_m)
        .collect();
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let (mut gt_used, mut box_used) = (vec![false; gt.len()], vec![false; boxes.len()]);
    let mut found = 0;
    for (_, g, b) in pairs {
        if !gt_used[g] && !box_used[b] {
            gt_used[g] = true;
            box_used[b] = true;
            found += 1;
        }
    }
    let on_a_vehicle = boxes
        .iter()
        .filter(|c| {
            gt.iter()
                .any(|g| bev_distance_m(&g.centre_m, c) <= rule.max_centre_distance_m)
        })
        .count();
    MatchStats {
        frames: 1,
        gt_counted: counted.len() as u32,
        gt_found: found,
        boxes: boxes.len() as u32,
        boxes_on_a_vehicle: on_a_vehicle as u32,
    }
}

/// Matches every `(ground-truth sample token, box centres)` frame; frames without ground truth are
/// an error (a stamp that maps to no simulated frame means the stamps were not carried through).
pub fn match_frames(
    gt: &BTreeMap<i64, Vec<GtBox>>,
    frames: &[(i64, Vec<[f64; 3]>)],
    rule: &MatchRule,
) -> anyhow::Result<MatchStats> {
    let mut total = MatchStats::default();
    for (token, boxes) in frames {
        let truth = gt
            .get(token)
            .with_context(|| format!("no ground truth for sample token {token}"))?;
        total.add(match_frame(truth, boxes, rule));
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    const RULE: MatchRule = MatchRule {
        range_m: 50.0,
        min_points: 30,
        max_centre_distance_m: 2.0,
    };

    fn gt(x: f64, y: f64, num_pts: u32) -> GtBox {
        GtBox {
            track_id: format!("{x},{y}"),
            detection_name: "car".into(),
            centre_m: [x, y, 0.8],
            num_pts,
        }
    }

    #[test]
    fn boxes_on_the_vehicles_find_them_all() {
        let truth = [gt(10.0, 0.0, 200), gt(-20.0, 5.0, 80)];
        let s = match_frame(&truth, &[[10.5, 0.3, 0.7], [-19.0, 4.0, 0.9]], &RULE);
        assert_eq!(
            (s.gt_counted, s.gt_found, s.boxes, s.boxes_on_a_vehicle),
            (2, 2, 2, 2)
        );
        assert_eq!((s.recall(), s.precision()), (1.0, 1.0));
    }

    #[test]
    fn boxes_shifted_past_the_distance_find_nothing() {
        let truth = [gt(10.0, 0.0, 200), gt(-20.0, 5.0, 80)];
        let s = match_frame(&truth, &[[12.5, 0.0, 0.7], [-20.0, 7.1, 0.9]], &RULE);
        assert_eq!((s.gt_found, s.boxes_on_a_vehicle), (0, 0));
    }

    #[test]
    fn one_box_finds_one_of_two_close_vehicles() {
        let truth = [gt(10.0, 0.0, 200), gt(11.5, 0.0, 200)];
        let s = match_frame(&truth, &[[10.7, 0.0, 0.7]], &RULE);
        assert_eq!((s.gt_counted, s.gt_found, s.boxes_on_a_vehicle), (2, 1, 1));
    }

    #[test]
    fn far_or_sparse_vehicles_are_not_counted_but_their_boxes_are_on_a_vehicle() {
        let truth = [gt(60.0, 0.0, 500), gt(5.0, 5.0, 10)];
        let s = match_frame(&truth, &[[60.2, 0.0, 0.7], [5.0, 5.0, 0.7]], &RULE);
        assert_eq!(
            (s.gt_counted, s.gt_found, s.boxes, s.boxes_on_a_vehicle),
            (0, 0, 2, 2)
        );
        assert_eq!(s.recall(), 0.0, "nothing counted is no recall");
    }

    #[test]
    fn a_frame_without_ground_truth_is_an_error() {
        let truth = BTreeMap::from([(100, vec![gt(1.0, 1.0, 100)])]);
        let err = match_frames(&truth, &[(101, vec![])], &RULE).unwrap_err();
        assert!(err.to_string().contains("101"), "{err}");
        let s = match_frames(&truth, &[(100, vec![[1.0, 1.0, 0.0]])], &RULE).unwrap();
        assert_eq!((s.frames, s.gt_found), (1, 1));
    }

    #[test]
    fn live_stamps_map_back_to_bag_stamps() {
        let peer: PeerSummary = parse_summary(
            r#"{"topics":["/a","/b"],"published":{"/a":2,"/b":1},"tf_static_published":1,
                "ouster_layout":true,"layouts":{},"lateness_ms":null,"stopped_by":"end",
                "frames":[["/a",100,5000],["/b",100,5003],["/a",200,5101]]}"#,
        )
        .unwrap();
        assert_eq!(
            peer.bag_stamp_of_live(),
            BTreeMap::from([(5000, 100), (5003, 100), (5101, 200)])
        );
    }
}
