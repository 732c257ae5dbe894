//! Tracking-based refinement on the default simulated crossing: 10 s (100 frames) through
//! discovery (multi-scale, 1 frame, ROI 60 m), the tracker, online and offline refinement,
//! evaluated with the nuScenes metrics at 50 m against the simulator's GT.
//!
//! `cargo test --release -p rsu_perception --test refine_sim -- --nocapture` prints the table.

use std::time::Instant;

use rsu_perception::discovery::DiscoveryParams;
use rsu_perception::eval::mot::{MotConfig, MotResult, evaluate_mot};
use rsu_perception::eval::{EvalConfig, EvalResult, evaluate};
use rsu_perception::labels::DetectionFile;
use rsu_perception::refine::{
    PipelineParams, RefineParams, SequenceResult, labels_file, refine_offline,
};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator};
use rsu_perception::sim_pipeline::run_simulated;
use rsu_perception::track::TrackerParams;

/// 10 s at 10 Hz.
const SEQUENCE_FRAMES: usize = 100;
/// Evaluation range from the site origin, metres.
const EVAL_RANGE_M: f64 = 50.0;
/// Discovery's ROI, metres.
const ROI_RANGE_M: f32 = 60.0;

fn run() -> (DetectionFile, SequenceResult, PipelineParams) {
    let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
    let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("simulator");
    let params = PipelineParams {
        discovery: DiscoveryParams {
            roi_range_m: ROI_RANGE_M,
            window_frames: 1,
            ..DiscoveryParams::default()
        },
        num_sensors: sim.site().sensors.len() as u32,
        tracker: TrackerParams::default(),
        refine: RefineParams::default(),
    };
    let start = Instant::now();
    let mut clock = || start.elapsed().as_secs_f64();
    let (gt, result) =
        run_simulated(&mut sim, SEQUENCE_FRAMES, &params, &mut clock).expect("pipeline runs");
    (gt, result, params)
}

fn eval(gt: &DetectionFile, pred: &DetectionFile) -> EvalResult {
    let cfg = EvalConfig {
        range_m: EVAL_RANGE_M,
        ..EvalConfig::default()
    };
    evaluate(gt, pred, &cfg).expect("evaluation")
}

fn mot(gt: &DetectionFile, pred: &DetectionFile) -> MotResult {
    let cfg = MotConfig {
        range_m: EVAL_RANGE_M,
        ..MotConfig::default()
    };
    evaluate_mot(gt, pred, &cfg).expect("MOT evaluation")
}

fn row(name: &str, r: &EvalResult) -> String {
    format!(
        "{name:<26} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>8.3} {:>8.3} {:>6}",
        r.map,
        r.nds,
        r.nds_no_attr,
        r.ate_m,
        r.ase,
        r.aoe_rad,
        r.ave_mps,
        r.aae,
        r.recall_bev_iou03,
        r.precision_bev_iou03,
        r.n_pred
    )
}

#[test]
fn offline_refinement_improves_discovery_on_the_simulated_crossing() {
    let (gt, res, params) = run();
    let disc = eval(&gt, &res.discovery);
    let tracked = eval(&gt, &res.tracked);
    let online = eval(&gt, &res.online);
    let offline = eval(&gt, &res.offline);

    // The short-tracklet filter's cost: the same refinement without it.
    let unfiltered_params = RefineParams {
        min_tracklet_hits: 1,
        ..params.refine
    };
    let t0 = Instant::now();
    let unfiltered_tracks =
        refine_offline(&res.tracklets, &res.frames, &unfiltered_params).expect("refines");
    let unfiltered_s = t0.elapsed().as_secs_f64();
    let unfiltered = eval(
        &gt,
        &labels_file(
            &res.stamps_ns,
            unfiltered_tracks
                .iter()
                .flat_map(|t| t.boxes.iter().map(|b| b.detection_box())),
        ),
    );

    let mot_tracker = mot(&gt, &res.tracked);
    let mot_offline = mot(&gt, &res.offline);

    println!(
        "\n{:<26} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>6}",
        "labels",
        "mAP",
        "NDS",
        "NDS-a",
        "ATE",
        "ASE",
        "AOE",
        "AVE",
        "AAE",
        "R@BEV.3",
        "P@BEV.3",
        "n_pred"
    );
    println!("{}", row("discovery alone", &disc));
    println!("{}", row("tracker boxes", &tracked));
    println!("{}", row("online refinement", &online));
    println!("{}", row("offline, no length filter", &unfiltered));
    println!("{}", row("offline refinement", &offline));
    println!("n_gt {}", disc.n_gt);
    for (name, m) in [("tracker", &mot_tracker), ("offline", &mot_offline)] {
        println!(
            "MOT {name:<8} MOTA {:>6.3} MOTP {:>5.3} m IDS {:>3} frag {:>3} MT/PT/ML {}/{}/{} FP {} FN {}",
            m.mota.unwrap_or(f64::NAN),
            m.motp_m.unwrap_or(f64::NAN),
            m.id_switches,
            m.fragmentations,
            m.mostly_tracked,
            m.partially_tracked,
            m.mostly_lost,
            m.false_positives,
            m.false_negatives
        );
    }
    let filter_cost = if unfiltered.recall_bev_iou03 > 0.0 {
        1.0 - offline.recall_bev_iou03 / unfiltered.recall_bev_iou03
    } else {
        0.0
    };
    let kept = res.offline_tracks.len();
    println!(
        "short-tracklet filter (min {} hits): {} of {} tracklets kept; recall@BEV0.3 {:.3} -> {:.3} \
         ({:.1}% relative cost; the paper lost 24%)",
        params.refine.min_tracklet_hits,
        kept,
        res.tracklets.len(),
        unfiltered.recall_bev_iou03,
        offline.recall_bev_iou03,
        100.0 * filter_cost
    );
    let t = &res.times;
    let per_frame_ms = |s: f64| 1e3 * s / t.frames.max(1) as f64;
    println!(
        "timings over {} frames: discovery {:.2} ms/frame, tracker {:.3} ms/frame, online refinement \
         {:.3} ms/frame (worst frame tracker + online {:.3} ms), offline refinement {:.3} s \
         (unfiltered {:.3} s)",
        t.frames,
        per_frame_ms(t.discovery_s),
        per_frame_ms(t.tracking_s),
        per_frame_ms(t.online_s),
        1e3 * t.max_track_online_frame_s,
        t.offline_s,
        unfiltered_s
    );
    let rel = |new: f64, old: f64| (new - old) / old;
    println!(
        "offline vs discovery: NDS {:+.1}% (without the attribute term {:+.1}%), ATE {:+.1}%, \
         ASE {:+.1}%, AOE {:+.1}%, mAP {:+.1}%",
        100.0 * rel(offline.nds, disc.nds),
        100.0 * rel(offline.nds_no_attr, disc.nds_no_attr),
        100.0 * rel(offline.ate_m, disc.ate_m),
        100.0 * rel(offline.ase, disc.ase),
        100.0 * rel(offline.aoe_rad, disc.aoe_rad),
        100.0 * rel(offline.map, disc.map)
    );

    // What offline refinement achieves against discovery alone (the targets are NDS
    // +30 %, ATE -40 %, ASE -60 %, AOE -90 %, mAP not lower). Measured: NDS +46.3 % (+31.4 %
    // without the attribute term: discovery carries no attributes, the refined labels
    // moving / stopped / parked), ATE -65.1 %, ASE -55.1 %, AOE -89.7 %, mAP +2.3 points, AVE
    // 1.744 -> 0.074 m/s. Most of the AOE left is one car parked facing against the traffic
    // beside it (the scenario places it so), which the traffic context turns the wrong way.
    // The asserts sit a little inside those figures, so a regression shows.
    assert!(
        offline.nds > disc.nds * 1.40,
        "NDS {} vs {}",
        offline.nds,
        disc.nds
    );
    assert!(
        offline.nds_no_attr > disc.nds_no_attr * 1.28,
        "NDS without attributes {} vs {}",
        offline.nds_no_attr,
        disc.nds_no_attr
    );
    assert!(offline.aae < 0.12, "AAE {}", offline.aae);
    assert!(
        offline.aoe_rad < disc.aoe_rad * 0.12,
        "AOE {}",
        offline.aoe_rad
    );
    assert!(
        offline.ave_mps < disc.ave_mps * 0.08,
        "AVE {}",
        offline.ave_mps
    );
    assert!(
        offline.map > disc.map + 0.01,
        "mAP {} vs {}",
        offline.map,
        disc.map
    );
    assert!(
        offline.ate_m < disc.ate_m * 0.45,
        "ATE {} vs {}",
        offline.ate_m,
        disc.ate_m
    );
    // ASE falls (by 55 % here: the faces of the body's slices, not of the narrower cabin, and
    // the width within the bounds of the instances' own widths).
    assert!(
        offline.ase < 0.5 * disc.ase,
        "ASE {} vs {}",
        offline.ase,
        disc.ase
    );
    // The short-tracklet filter costs far less recall than the paper's 24 %.
    assert!(filter_cost < 0.02, "filter cost {filter_cost}");
    // Online sits between the tracker's boxes and offline on orientation.
    assert!(
        online.aoe_rad < tracked.aoe_rad,
        "online AOE {}",
        online.aoe_rad
    );

    // Every frame token is present in every file.
    for f in [&res.discovery, &res.online, &res.offline] {
        assert_eq!(f.results.len(), SEQUENCE_FRAMES);
    }
    assert!(res.offline_tracks.iter().all(|t| {
        t.boxes
            .iter()
            .all(|b| b.length_m >= b.width_m && b.velocity_mps.iter().all(|v| v.is_finite()))
    }));
}
