//! The cores fed through their messages (and CDR, as DDS and bags carry them) label exactly as
//! the perception stages do on the structs in one process: the messages carry everything the
//! next core reads.

use rsu_msgs::rsu::DiscoveredObjectArray;
use rsu_perception::labels::{DetectionBox, DetectionFile};
use rsu_perception::refine::{PipelineParams, RefineParams, SequenceResult, run_sequence};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator, site_sync_frame};
use rsu_perception::track::TrackerParams;
use rsu_pipeline::cdr::{from_cdr, to_cdr};
use rsu_pipeline::convert::{ObjectFrame, boxes_of_tracked, to_discovered_msg};
use rsu_pipeline::{Method, RecorderCore, TrackerCore};

/// Frames of the default crossing (4 s: tracks are born, move and some end).
const FRAMES: usize = 40;

/// The in-process run of every stage on the structs, with the `refined` method's discovery.
fn in_process() -> SequenceResult {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("simulator");
    let site = sim.site();
    let params = PipelineParams {
        discovery: Method::Refined.params(60.0, false),
        num_sensors: site.sensors.len() as u32,
        tracker: TrackerParams::default(),
        refine: RefineParams::default(),
    };
    let frames: Vec<_> = (0..FRAMES)
        .map(|_| site_sync_frame(&sim.next_frame(), &site))
        .collect();
    run_sequence(frames, &params, &mut || 0.0).expect("pipeline runs")
}

/// Each discovered frame as the discovery node publishes it, through CDR and back.
fn messages(result: &SequenceResult) -> Vec<DiscoveredObjectArray> {
    let names = vec!["lidar_0".to_owned(), "lidar_1".to_owned()];
    result
        .frames
        .iter()
        .map(|f| {
            let frame = ObjectFrame {
                stamp_ns: f.stamp_ns,
                objects: f.objects.clone(),
            };
            let bytes = to_cdr(&to_discovered_msg(&frame, "site", &names)).expect("encodes");
            from_cdr(&bytes).expect("decodes")
        })
        .collect()
}

/// Every box of a file, in a canonical order (frame, track, then position).
fn canonical(file: &DetectionFile) -> Vec<DetectionBox> {
    let mut boxes: Vec<DetectionBox> = file.results.values().flatten().cloned().collect();
    boxes.sort_by(|a, b| {
        a.sample_token
            .cmp(&b.sample_token)
            .then_with(|| a.track_id.cmp(&b.track_id))
            .then(a.translation[0].total_cmp(&b.translation[0]))
    });
    boxes
}

fn canonical_boxes(boxes: Vec<DetectionBox>) -> Vec<DetectionBox> {
    let mut file = DetectionFile::default();
    for b in boxes {
        file.results
            .entry(b.sample_token.clone())
            .or_default()
            .push(b);
    }
    canonical(&file)
}

#[test]
fn tracker_core_through_messages_equals_the_in_process_tracker_and_online_refinement() {
    let result = in_process();
    let msgs = messages(&result);
    assert!(!result.tracked.results.is_empty());
    for (online, expected) in [(false, &result.tracked), (true, &result.online)] {
        let mut core =
            TrackerCore::new(TrackerParams::default(), RefineParams::default(), online).unwrap();
        let mut boxes = Vec::new();
        for m in &msgs {
            boxes.extend(boxes_of_tracked(&core.push(m).unwrap()));
        }
        let got = canonical_boxes(boxes);
        assert!(!got.is_empty(), "online {online}: no tracked boxes");
        assert_eq!(got, canonical(expected), "online {online}");
    }
}

#[test]
fn recorder_core_through_messages_equals_the_in_process_offline_refinement() {
    let result = in_process();
    let msgs = messages(&result);
    let mut core = RecorderCore::new(TrackerParams::default(), RefineParams::default()).unwrap();
    let mut boxes = Vec::new();
    let mut before_finish = 0;
    for m in &msgs {
        boxes.extend(core.push(m).unwrap());
        before_finish = boxes.len();
    }
    boxes.extend(core.finish().unwrap());
    let got = canonical_boxes(boxes);
    assert!(!got.is_empty(), "no refined labels");
    assert_eq!(got, canonical(&result.offline));
    // Some tracklets ended inside the sequence and were labeled before its end (streaming).
    assert!(before_finish > 0, "no tracklet was refined before finish()");
}
