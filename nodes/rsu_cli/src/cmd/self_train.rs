//! `rsu self-train`: the paper's self-training rounds. Round 1 trains the detector on the labels
//! `rsu label` discovered; every round then runs its detector over the training bags, keeps the
//! boxes scored at least `--score-threshold`, gives each box the frame's non-ground points inside
//! it and refines them through the tracker and offline refinement (the recorder core, as
//! `rsu label` does for discovered objects); the refined boxes are the next round's labels.
//!
//! ```text
//! labels_0 ─► train ─► ckpt_1 ─► infer (score >= T) ─► boxes + points ─► RecorderCore ─► labels_1
//!          ─► train (from ckpt_1) ─► ckpt_2 ─► ... ─► labels_R
//!                                   └─► --eval-bag: infer ─► rsu eval vs --eval-gt ─► table row
//! ```
//!
//! Layout of `--out`: `round-R/checkpoint/` (an `rsu train` checkpoint), `round-R/labels/K.json`
//! (the pseudo-labels of training bag K, `rsu label`'s format), `round-R/eval/labels.json` (the
//! detector on the evaluation bag), `rounds.json`, `rounds.md` and `rounds.png` (the table and
//! its curves). Running the same command again resumes: a finished round's files are kept, a
//! checkpoint is resumed as `rsu train` resumes it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use rsu_detector::{DecodeOptions, Detection, Detector, Manifest};
use rsu_perception::discovery::{BoxPrior, PriorParams, SyncFrame};
use rsu_perception::eval::EvalResult;
use rsu_pipeline::params::LabelParams;
use rsu_pipeline::{BagSource, BagSourceOptions, DiscoveryCore, Flow, LabelSet, RecorderCore};
use serde::Serialize;
use serde_json::json;

use super::chart::{Series, YAxis, line_chart};
use super::detector::NetArgs;
use super::{eval, infer, train};

/// `rsu self-train` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bags to train on, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub bags: Vec<PathBuf>,
    /// The labels of round 1: one labels.json per bag as `rsu label` writes them, same order.
    #[arg(long, value_delimiter = ',', required = true)]
    pub labels: Vec<PathBuf>,
    /// Output directory (see the module docs for its layout; an earlier run there is resumed).
    #[arg(long)]
    pub out: PathBuf,
    /// Rounds of training (round 1 on --labels, each later one on the pseudo-labels before it).
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Detector boxes scored lower are not pseudo-labels (calibrated scores, 0..1).
    #[arg(long, default_value_t = 0.3)]
    pub score_threshold: f32,
    /// Epochs of each round.
    #[arg(long, default_value_t = 5)]
    pub epochs: usize,
    /// A checkpoint already trained on --labels (`rsu train`) to take as round 1 instead of
    /// training it.
    #[arg(long)]
    pub first: Option<PathBuf>,
    /// Every round starts from random weights (default: from the round before's).
    #[arg(long)]
    pub from_scratch: bool,
    /// A held-out bag each round's detector is evaluated on (with --eval-gt).
    #[arg(long, requires = "eval_gt")]
    pub eval_bag: Option<PathBuf>,
    /// Ground truth of --eval-bag (a nuScenes detection file, e.g. `rsu simulate`'s gt.json).
    #[arg(long, requires = "eval_bag")]
    pub eval_gt: Option<PathBuf>,
    /// Ground truth of the training bags, one per bag: each round's pseudo-labels (and round 1's
    /// --labels) are evaluated against it too.
    #[arg(long, value_delimiter = ',')]
    pub gt: Vec<PathBuf>,
    /// Evaluation range (`rsu eval --range-m`), metres from the site origin.
    #[arg(long, default_value_t = 50.0)]
    pub eval_range_m: f64,
    /// Frames per optimizer step.
    #[arg(long, default_value_t = 2)]
    pub batch_size: usize,
    /// Peak learning rate of each round.
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    /// Fraction of each bag's frames (its last ones) held out for the validation loss and the
    /// score calibration.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// Seed of round 1 (round R uses seed + R - 1).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parameters files for the discovery (ground) and recorder (tracking, refinement) cores,
    /// as `rsu label --params-file` takes them.
    #[arg(long = "params-file", value_delimiter = ',')]
    pub params_file: Vec<PathBuf>,
    /// The grid and network of round 1 (later rounds keep them).
    #[command(flatten)]
    pub net: NetArgs,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// One row of the rounds table.
#[derive(Debug, Clone, Serialize)]
pub struct Round {
    /// 0 for the input labels, then 1..=R.
    pub round: usize,
    /// The checkpoint (none for round 0).
    pub checkpoint: Option<String>,
    /// The detector on the evaluation bag.
    pub detector: Option<Scores>,
    /// The labels this round produced (round 0: --labels), mean over the training bags with GT.
    pub labels: Option<Scores>,
    /// Pseudo-label boxes written (round 0: boxes in --labels).
    pub label_boxes: usize,
    /// Detector boxes kept by the score threshold, over the training bags.
    pub kept_detections: usize,
    /// Wall time of the round, seconds (0 for a round found done).
    pub seconds: f64,
}

/// The figures of one evaluation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Scores {
    /// Mean AP.
    #[serde(rename = "mAP")]
    pub map: f64,
    /// nuScenes detection score.
    #[serde(rename = "NDS")]
    pub nds: f64,
    /// Recall at BEV IoU 0.3.
    pub recall_bev_iou03: f64,
}

impl Scores {
    fn of(r: &EvalResult) -> Self {
        Self {
            map: r.map,
            nds: r.nds,
            recall_bev_iou03: r.recall_bev_iou03,
        }
    }

    fn mean(all: &[Scores]) -> Option<Self> {
        let n = all.len() as f64;
        (!all.is_empty()).then(|| Self {
            map: all.iter().map(|s| s.map).sum::<f64>() / n,
            nds: all.iter().map(|s| s.nds).sum::<f64>() / n,
            recall_bev_iou03: all.iter().map(|s| s.recall_bev_iou03).sum::<f64>() / n,
        })
    }
}

/// What a run did.
#[derive(Debug)]
pub struct Summary {
    /// Whether every bag was read to its end.
    pub complete: bool,
}

fn check(args: &Args) -> anyhow::Result<()> {
    if args.bags.len() != args.labels.len() {
        bail!(
            "--bags has {} entries but --labels {}: give one labels file per bag",
            args.bags.len(),
            args.labels.len()
        );
    }
    if !args.gt.is_empty() && args.gt.len() != args.bags.len() {
        bail!(
            "--gt has {} entries but --bags {}: give one ground truth per training bag",
            args.gt.len(),
            args.bags.len()
        );
    }
    anyhow::ensure!(
        (1..=20).contains(&args.rounds),
        "--rounds must be in 1..=20"
    );
    anyhow::ensure!(
        (0.0..1.0).contains(&args.score_threshold),
        "--score-threshold must be in 0..1, got {}",
        args.score_threshold
    );
    anyhow::ensure!(args.epochs >= 1, "--epochs must be at least 1");
    Ok(())
}

/// Runs `rsu self-train`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    check(&args)?;
    let params = LabelParams::load(&args.params_file).context("--params-file")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut complete = true;
    let mut rounds = vec![Round {
        round: 0,
        checkpoint: None,
        detector: None,
        labels: labels_scores(&args, &args.labels)?,
        label_boxes: count_boxes(&args.labels)?,
        kept_detections: 0,
        seconds: 0.0,
    }];
    let mut labels = args.labels.clone();
    for r in 1..=args.rounds {
        let started = Instant::now();
        let dir = args.out.join(format!("round-{r}"));
        let ckpt = match (&args.first, r) {
            (Some(first), 1) => first.clone(),
            _ => dir.join("checkpoint"),
        };
        let trained = Manifest::exists(&ckpt)
            && Manifest::read(&ckpt).is_ok_and(|m| m.epochs_done >= args.epochs);
        if (r > 1 || args.first.is_none()) && !trained {
            println!(
                "round {r}/{}: training on {} label files -> {}",
                args.rounds,
                labels.len(),
                ckpt.display()
            );
            let previous = rounds.last().and_then(|p| p.checkpoint.clone());
            train::run(train::Args {
                bags: args.bags.clone(),
                labels: labels.clone(),
                out: ckpt.clone(),
                epochs: args.epochs,
                batch_size: args.batch_size,
                learning_rate: args.learning_rate,
                min_score: train::DEFAULT_MIN_SCORE,
                val_fraction: args.val_fraction,
                no_augment: false,
                seed: args.seed + r as u64 - 1,
                init: previous.filter(|_| !args.from_scratch).map(PathBuf::from),
                net: args.net.clone(),
                quiet: args.quiet,
            })
            .with_context(|| format!("round {r}: training"))?;
        }
        let detector = Detector::load(&ckpt)
            .with_context(|| format!("round {r}: loading {}", ckpt.display()))?;
        let label_dir = dir.join("labels");
        std::fs::create_dir_all(&label_dir)
            .with_context(|| format!("creating {}", label_dir.display()))?;
        let mut next = Vec::new();
        let (mut boxes, mut kept) = (0, 0);
        for (k, bag) in args.bags.iter().enumerate() {
            let path = label_dir.join(format!("{k}.json"));
            if !path.exists() {
                println!(
                    "round {r}/{}: pseudo-labels of {} -> {}",
                    args.rounds,
                    bag.display(),
                    path.display()
                );
                let p = pseudo_label(
                    bag,
                    &detector,
                    args.score_threshold,
                    &params,
                    &path,
                    (r, &ckpt),
                    args.quiet,
                )
                .with_context(|| format!("round {r}: pseudo-labels of {}", bag.display()))?;
                complete &= p.bag_error.is_none();
            }
            let (n, k) = count_pseudo(&path)?;
            boxes += n;
            kept += k;
            next.push(path);
        }
        let detector_scores = match (&args.eval_bag, &args.eval_gt) {
            (Some(bag), Some(gt)) => {
                let out = dir.join("eval");
                let pred = out.join("labels.json");
                if !pred.exists() {
                    let s = infer::run(infer::Args {
                        bag: bag.clone(),
                        checkpoint: ckpt.clone(),
                        out: out.clone(),
                        score_threshold: DecodeOptions::default().score_threshold,
                        quiet: args.quiet,
                    })
                    .with_context(|| format!("round {r}: detecting in --eval-bag"))?;
                    complete &= s.complete();
                }
                Some(Scores::of(&eval::evaluate_files(
                    gt,
                    &pred,
                    args.eval_range_m,
                )?))
            }
            _ => None,
        };
        rounds.push(Round {
            round: r,
            checkpoint: Some(ckpt.display().to_string()),
            detector: detector_scores,
            labels: labels_scores(&args, &next)?,
            label_boxes: boxes,
            kept_detections: kept,
            seconds: started.elapsed().as_secs_f64(),
        });
        write_table(&args.out, &rounds)?;
        labels = next;
    }
    print!("{}", table(&rounds));
    Ok(Summary { complete })
}

/// Mean scores of `labels` (one per training bag) against `--gt`, when given.
fn labels_scores(args: &Args, labels: &[PathBuf]) -> anyhow::Result<Option<Scores>> {
    let all = args
        .gt
        .iter()
        .zip(labels)
        .map(|(gt, l)| eval::evaluate_files(gt, l, args.eval_range_m).map(|r| Scores::of(&r)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(Scores::mean(&all))
}

/// Boxes of a pseudo-labels file, and the detections its round kept (its `meta`).
fn count_pseudo(path: &Path) -> anyhow::Result<(usize, usize)> {
    let f = rsu_perception::labels::DetectionFile::read(path)
        .with_context(|| format!("reading {}", path.display()))?;
    let kept = f.meta.get(KEPT_KEY).and_then(serde_json::Value::as_u64);
    Ok((
        f.results.values().map(Vec::len).sum(),
        kept.unwrap_or(0) as usize,
    ))
}

/// The `meta` key of a pseudo-labels file with the detections kept by the score threshold.
const KEPT_KEY: &str = "kept_detections";

fn count_boxes(files: &[PathBuf]) -> anyhow::Result<usize> {
    files.iter().try_fold(0, |n, p| {
        let f = rsu_perception::labels::DetectionFile::read(p)
            .with_context(|| format!("reading {}", p.display()))?;
        Ok(n + f.results.values().map(Vec::len).sum::<usize>())
    })
}

/// What pseudo-labeling one bag did.
struct Pseudo {
    bag_error: Option<String>,
}

/// The detector's boxes on every frame of `bag`, kept at `threshold` and up, with their points,
/// through the recorder core (tracking, offline refinement), written to `out` as labels.
fn pseudo_label(
    bag: &Path,
    detector: &Detector,
    threshold: f32,
    params: &LabelParams,
    out: &Path,
    (round, ckpt): (usize, &Path),
    quiet: bool,
) -> anyhow::Result<Pseudo> {
    let d = &params.discovery;
    let mut src = BagSource::open(
        bag,
        &BagSourceOptions {
            fixed_frame: (!d.fixed_frame.is_empty()).then(|| d.fixed_frame.clone()),
            ..BagSourceOptions::default()
        },
    )?;
    let topics = src.placer.topics().to_vec();
    let site_frame = src.placer.fixed_frame().to_owned();
    let max_gap_ns = (d.max_sync_gap_ms * 1e6).round() as i64;
    let mut core = DiscoveryCore::new(d.discovery.clone(), topics, max_gap_ns, site_frame)
        .context("discovery parameters")?;
    src.placer.warn = false;
    super::label::warm_up_ground(&mut src, &mut core, d.ground_warmup_frames as usize)?;
    src.placer.warn = true;
    src.placer.reset_counts();

    let r = &params.recorder;
    let mut recorder = RecorderCore::new(r.tracker, r.refine).context("recorder parameters")?;
    let mut labels = LabelSet::new();
    let mut encoder = detector.encoder();
    let options = DecodeOptions {
        score_threshold: threshold,
        ..DecodeOptions::default()
    };
    let prior = PriorParams::default();
    let mut kept = 0;
    let bar = super::progress_bar(
        quiet,
        src.expected_frames(),
        "pseudo-labels [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
    );
    let mut each =
        |frame: SyncFrame, core: &mut DiscoveryCore, labels: &mut LabelSet| -> anyhow::Result<()> {
            let features = encoder.encode(&frame);
            let boxes: Vec<BoxPrior> = detector
                .detect(&features, &options)
                .iter()
                .map(Detection::prior)
                .collect();
            kept += boxes.len();
            let stamp_ns = frame.stamp_ns;
            let discovered = core.boxes_frame(frame, &boxes, &prior);
            labels.frame(stamp_ns, Vec::new());
            labels.add(recorder.push(&discovered.msg)?);
            bar.inc(1);
            Ok(())
        };
    let bag_error = src.for_each_input(|input| {
        for frame in core.assemble(input)? {
            each(frame, &mut core, &mut labels)?;
        }
        Ok(Flow::Continue)
    })?;
    for frame in core.finish_sync() {
        each(frame, &mut core, &mut labels)?;
    }
    bar.finish_and_clear();
    labels.add(recorder.finish().context("offline refinement")?);
    let meta = labels.meta_mut();
    meta.insert("method".into(), json!("self-train"));
    meta.insert("round".into(), json!(round));
    meta.insert("checkpoint".into(), json!(ckpt.display().to_string()));
    meta.insert("score_threshold".into(), json!(threshold));
    meta.insert(KEPT_KEY.into(), json!(kept));
    meta.insert("use_lidar".into(), json!(true));
    if let Some(e) = &bag_error {
        meta.insert("bag_error".into(), json!(e));
    }
    labels.write(out)?;
    println!(
        "{} frames, {kept} detections kept at score >= {threshold}, {} labels -> {}",
        labels.frames(),
        labels.boxes(),
        out.display()
    );
    Ok(Pseudo { bag_error })
}

/// The rounds as a Markdown table.
fn table(rounds: &[Round]) -> String {
    let pct = |s: Option<Scores>, f: fn(&Scores) -> f64| {
        s.map_or("-".to_owned(), |s| format!("{:.2}", 100.0 * f(&s)))
    };
    let mut t = String::from(
        "| round | detector mAP | detector NDS | labels mAP | labels NDS | labels recall | label boxes | kept detections | seconds |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rounds {
        t += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |\n",
            if r.round == 0 {
                "0 (input labels)".to_owned()
            } else {
                r.round.to_string()
            },
            pct(r.detector, |s| s.map),
            pct(r.detector, |s| s.nds),
            pct(r.labels, |s| s.map),
            pct(r.labels, |s| s.nds),
            pct(r.labels, |s| s.recall_bev_iou03),
            r.label_boxes,
            r.kept_detections,
            r.seconds
        );
    }
    t
}

/// rounds.json, rounds.md and rounds.png in `out`.
fn write_table(out: &Path, rounds: &[Round]) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(rounds)?;
    super::label::write_atomic(&out.join("rounds.json"), &json)?;
    super::label::write_atomic(&out.join("rounds.md"), &table(rounds))?;
    let series = |name: &str, colour, pick: fn(&Round) -> Option<f64>| Series {
        name: name.into(),
        colour,
        points: rounds
            .iter()
            .filter_map(|r| pick(r).map(|v| (r.round as f64, v)))
            .collect(),
    };
    let all = [
        series("detector mAP", [70, 140, 255], |r| {
            r.detector.map(|s| s.map)
        }),
        series("detector NDS", [20, 60, 160], |r| r.detector.map(|s| s.nds)),
        series("labels mAP", [255, 150, 40], |r| r.labels.map(|s| s.map)),
        series("labels NDS", [180, 80, 0], |r| r.labels.map(|s| s.nds)),
    ];
    // The axis from the lowest figure's tenth down, to 1: rounds differ by points, not tens.
    let lowest = all
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(1.0_f64, f64::min);
    let lo = ((lowest - 0.02) * 10.0).floor().clamp(0.0, 9.0) / 10.0;
    line_chart(
        &out.join("rounds.png"),
        "self-training rounds",
        &format!("rounds 0..{}", rounds.len() - 1),
        (0.0, (rounds.len() - 1).max(1) as f64),
        YAxis::Linear(lo, 1.0),
        &all,
    )
}
