//! `rsu infer`: runs a detector checkpoint on every frame of a bag and writes DIR/labels.json in
//! the format `rsu label` writes (every frame a key, boxes in the site frame, scores in 0..1).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use rsu_detector::{DecodeOptions, Detector};
use rsu_perception::labels::{DetectionBox, DetectionFile, VEHICLE};
use rsu_perception::refine::{MotionState, RefineParams};
use rsu_perception::stats::quantile_nearest_rank;
use serde_json::json;

use super::detector::for_each_frame;

/// `rsu infer` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bag to detect vehicles in.
    #[arg(long)]
    pub bag: PathBuf,
    /// A checkpoint directory written by `rsu train`.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Output directory (DIR/labels.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Boxes scored lower are not written.
    #[arg(long, default_value_t = DecodeOptions::default().score_threshold)]
    pub score_threshold: f32,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// What a run did.
#[derive(Debug)]
pub struct Summary {
    /// The bag error that ended reading early, if any.
    pub bag_error: Option<String>,
}

impl Summary {
    /// Whether the whole bag was read.
    pub fn complete(&self) -> bool {
        self.bag_error.is_none()
    }
}

/// Runs `rsu infer`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    anyhow::ensure!(
        (0.0..1.0).contains(&args.score_threshold),
        "--score-threshold must be in 0..1, got {}",
        args.score_threshold
    );
    let detector = Detector::load(&args.checkpoint)
        .with_context(|| format!("--checkpoint {}", args.checkpoint.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let options = DecodeOptions {
        score_threshold: args.score_threshold,
        ..DecodeOptions::default()
    };
    let stationary = RefineParams::default().stationary_speed_mps;
    let mut encoder = detector.encoder();
    let mut results: BTreeMap<String, Vec<DetectionBox>> = BTreeMap::new();
    let mut times_ms = Vec::new();
    let bar = super::progress_bar(
        args.quiet,
        0,
        "infer [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
    );
    let bag_error = for_each_frame(
        &args.bag,
        |n| bar.set_length(n),
        |frame| {
            let t = Instant::now();
            let features = encoder.encode(&frame);
            let detections = detector.detect(&features, &options);
            times_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let token = DetectionFile::token(frame.stamp_ns);
            let boxes = detections
                .iter()
                .map(|d| {
                    let speed = f64::from(d.velocity_mps[0].hypot(d.velocity_mps[1]));
                    DetectionBox {
                        sample_token: token.clone(),
                        translation: d.center_m.map(f64::from),
                        size: [d.size_m[1].into(), d.size_m[0].into(), d.size_m[2].into()],
                        rotation: DetectionBox::rotation_from_yaw(d.yaw_rad.into()),
                        velocity: d.velocity_mps.map(f64::from),
                        detection_name: VEHICLE.into(),
                        detection_score: d.score.into(),
                        // One frame cannot say whether a still vehicle has moved: still is parked.
                        attribute_name: MotionState::classify(speed, false, stationary)
                            .attribute_name()
                            .into(),
                        track_id: None,
                        num_pts: None,
                        category: None,
                        heading_source: None,
                    }
                })
                .collect();
            results.insert(token, boxes);
            bar.inc(1);
            Ok(())
        },
    )
    .with_context(|| format!("reading --bag {}", args.bag.display()))?;
    bar.finish_and_clear();
    let mean_ms = times_ms.iter().sum::<f64>() / times_ms.len().max(1) as f64;
    let p95 = quantile_nearest_rank(&mut times_ms, 0.95).unwrap_or(0.0);
    let boxes: usize = results.values().map(Vec::len).sum();
    let mut meta = BTreeMap::new();
    meta.insert("method".into(), json!("detector"));
    meta.insert(
        "checkpoint".into(),
        json!(args.checkpoint.display().to_string()),
    );
    meta.insert("use_lidar".into(), json!(true));
    meta.insert(
        "inference_ms_mean".into(),
        json!((mean_ms * 100.0).round() / 100.0),
    );
    if let Some(e) = &bag_error {
        meta.insert("bag_error".into(), json!(e));
    }
    let file = DetectionFile { meta, results };
    let path = args.out.join("labels.json");
    file.write(&path)?;
    println!(
        "{} frames, {boxes} boxes -> {}; {mean_ms:.1} ms per frame (p95 {p95:.1}: features, network, decoding)",
        file.results.len(),
        path.display()
    );
    Ok(Summary { bag_error })
}
