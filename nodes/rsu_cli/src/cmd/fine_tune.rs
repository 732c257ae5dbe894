//! `rsu fine-tune`: fine-tunes a (self-trained) detector on a few manually labeled frames, the
//! paper's last step. `--frames N` frames are chosen from the bags, either the ones the detector
//! is least sure of and disagrees most with the pseudo-labels about (`--select least-confident`,
//! spread over the recordings) or at random (`--select random`, seeded); their manual labels
//! (`--manual`, e.g. `rsu simulate`'s gt.json standing in for a human's) are the training set.
//! `--mixed M` is the paper's mixed scheme: the chosen frames, repeated M times, plus every other
//! frame with its pseudo-label (`--labels`).
//!
//! Writes `--out`: `selection.json` (the chosen frames with their uncertainty), `manual/K.json`
//! (the manual labels of the chosen frames of bag K), `pseudo/K.json` (mixed: bag K's
//! pseudo-labels without the chosen frames), `checkpoint/` (an `rsu train` checkpoint whose
//! manifest names its starting checkpoint and every labels file).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use clap::ValueEnum;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rsu_detector::{Candidate, DecodeOptions, Detector, TrainBox, least_confident, uncertainty};
use rsu_perception::labels::{DetectionFile, VEHICLE};
use serde_json::json;

use super::detector::{NetArgs, for_each_frame};
use super::train;

/// How the frames to label are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Select {
    /// The frames the detector is least sure of (borderline scores, disagreement with the
    /// pseudo-labels), spread over the recordings.
    LeastConfident,
    /// Uniformly at random (seeded).
    Random,
}

/// `rsu fine-tune` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The checkpoint to start from (e.g. the last `rsu self-train` round's).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Bags whose frames may be labeled, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub bags: Vec<PathBuf>,
    /// The manual labels, one nuScenes detection file per bag (every frame of the bag that may
    /// be chosen must be a key), same order.
    #[arg(long, value_delimiter = ',', required = true)]
    pub manual: Vec<PathBuf>,
    /// Frames to take manual labels of, over all bags.
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    /// Mixed fine-tuning: the chosen frames repeated this many times plus every other frame with
    /// its pseudo-label (--labels). Absent: the chosen frames alone.
    #[arg(long)]
    pub mixed: Option<usize>,
    /// Pseudo-labels, one labels.json per bag (`rsu self-train`'s last round or `rsu label`):
    /// needed by --mixed, and used by --select least-confident to find disagreement.
    #[arg(long, value_delimiter = ',')]
    pub labels: Vec<PathBuf>,
    /// How the frames are chosen.
    #[arg(long, value_enum, default_value_t = Select::LeastConfident)]
    pub select: Select,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs over the fine-tuning set.
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Frames per optimizer step.
    #[arg(long, default_value_t = 2)]
    pub batch_size: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 5e-4)]
    pub learning_rate: f64,
    /// Seed of the random selection, the shuffles and the flips.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

fn check(args: &Args) -> anyhow::Result<()> {
    if args.bags.len() != args.manual.len() {
        bail!(
            "--bags has {} entries but --manual {}: give one manual labels file per bag",
            args.bags.len(),
            args.manual.len()
        );
    }
    if !args.labels.is_empty() && args.labels.len() != args.bags.len() {
        bail!(
            "--labels has {} entries but --bags {}: give one pseudo-labels file per bag",
            args.labels.len(),
            args.bags.len()
        );
    }
    if args.mixed.is_some() && args.labels.is_empty() {
        bail!("--mixed trains on the other frames' pseudo-labels: give them with --labels");
    }
    anyhow::ensure!(args.frames >= 1, "--frames must be at least 1");
    if let Some(m) = args.mixed {
        anyhow::ensure!((1..=100).contains(&m), "--mixed must be in 1..=100");
    }
    Ok(())
}

/// One bag's frames: their tokens in order, and each one's uncertainty when computed.
struct BagFrames {
    tokens: Vec<String>,
    uncertainty: Vec<f64>,
}

/// Runs `rsu fine-tune`.
pub fn run(args: Args) -> anyhow::Result<()> {
    check(&args)?;
    let manual = read_all(&args.manual, "--manual")?;
    let pseudo = read_all(&args.labels, "--labels")?;
    let detector = Detector::load(&args.checkpoint)
        .with_context(|| format!("--checkpoint {}", args.checkpoint.display()))?;
    let mut bags = Vec::new();
    for (k, bag) in args.bags.iter().enumerate() {
        bags.push(
            frames_of(
                bag,
                &detector,
                pseudo.get(k),
                args.select == Select::LeastConfident,
                args.quiet,
            )
            .with_context(|| format!("reading --bags {}", bag.display()))?,
        );
    }
    let candidates: Vec<Candidate> = bags
        .iter()
        .enumerate()
        .flat_map(|(k, b)| {
            let labeled = &manual[k].results;
            b.tokens
                .iter()
                .enumerate()
                .filter(move |(_, t)| labeled.contains_key(*t))
                .map(move |(f, _)| Candidate {
                    bag: k,
                    frame: f,
                    uncertainty: b.uncertainty.get(f).copied().unwrap_or(0.0),
                })
        })
        .collect();
    if candidates.len() < args.frames {
        bail!(
            "--frames {}: only {} frames of the bags have manual labels",
            args.frames,
            candidates.len()
        );
    }
    let chosen = match args.select {
        Select::LeastConfident => {
            // Spread: no two chosen frames of one bag closer than half the even spacing.
            let total: usize = bags.iter().map(|b| b.tokens.len()).sum();
            least_confident(&candidates, args.frames, total / (2 * args.frames))
        }
        Select::Random => {
            let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
            let mut c = candidates.clone();
            c.shuffle(&mut rng);
            c.truncate(args.frames);
            c.sort_by_key(|c| (c.bag, c.frame));
            c
        }
    };

    std::fs::create_dir_all(args.out.join("manual"))
        .with_context(|| format!("creating {}", args.out.display()))?;
    let selection: Vec<serde_json::Value> = chosen
        .iter()
        .map(|c| {
            json!({
                "bag": args.bags[c.bag].display().to_string(),
                "frame": c.frame,
                "sample_token": bags[c.bag].tokens[c.frame],
                "uncertainty": c.uncertainty,
            })
        })
        .collect();
    super::label::write_atomic(
        &args.out.join("selection.json"),
        &serde_json::to_string_pretty(&json!({
            "select": format!("{:?}", args.select),
            "frames": chosen.len(),
            "chosen": selection,
        }))?,
    )?;
    let (mut train_bags, mut train_labels) = (Vec::new(), Vec::new());
    for (k, bag) in args.bags.iter().enumerate() {
        let tokens: BTreeSet<&String> = chosen
            .iter()
            .filter(|c| c.bag == k)
            .map(|c| &bags[k].tokens[c.frame])
            .collect();
        if tokens.is_empty() && args.mixed.is_none() {
            continue;
        }
        let path = args.out.join("manual").join(format!("{k}.json"));
        subset(&manual[k], |t| tokens.contains(t), &args.manual[k], &path)?;
        for _ in 0..args.mixed.unwrap_or(1) {
            if !tokens.is_empty() {
                train_bags.push(bag.clone());
                train_labels.push(path.clone());
            }
        }
        if args.mixed.is_some() {
            std::fs::create_dir_all(args.out.join("pseudo"))?;
            let path = args.out.join("pseudo").join(format!("{k}.json"));
            subset(&pseudo[k], |t| !tokens.contains(t), &args.labels[k], &path)?;
            train_bags.push(bag.clone());
            train_labels.push(path);
        }
    }
    println!(
        "{} frames chosen ({:?}) -> {}; fine-tuning on {} label sets",
        chosen.len(),
        args.select,
        args.out.join("selection.json").display(),
        train_labels.len()
    );
    train::run(train::Args {
        bags: train_bags,
        labels: train_labels,
        out: args.out.join("checkpoint"),
        epochs: args.epochs,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        min_score: train::DEFAULT_MIN_SCORE,
        // Every manual frame is worth training on; the held-out loss and calibration would take
        // a tenth of them.
        val_fraction: 0.0,
        no_augment: false,
        seed: args.seed,
        init: Some(args.checkpoint.clone()),
        // The starting checkpoint's grid and network are used.
        net: NetArgs::default(),
        quiet: args.quiet,
    })
    .context("fine-tuning")?;
    Ok(())
}

fn read_all(paths: &[PathBuf], flag: &str) -> anyhow::Result<Vec<DetectionFile>> {
    paths
        .iter()
        .map(|p| DetectionFile::read(p).with_context(|| format!("reading {flag} {}", p.display())))
        .collect()
}

/// Writes the frames of `file` whose token `keep` accepts to `out`, its provenance in `meta`.
fn subset(
    file: &DetectionFile,
    keep: impl Fn(&String) -> bool,
    from: &Path,
    out: &Path,
) -> anyhow::Result<()> {
    let mut meta = file.meta.clone();
    meta.insert("subset_of".into(), json!(from.display().to_string()));
    let part = DetectionFile {
        meta,
        results: file
            .results
            .iter()
            .filter(|(t, _)| keep(t))
            .map(|(t, b)| (t.clone(), b.clone()))
            .collect(),
    };
    part.write(out)
        .with_context(|| format!("writing {}", out.display()))
}

/// The tokens of every frame of `bag`, and with `score` each frame's uncertainty under
/// `detector` (against the frame's pseudo-labels when given).
fn frames_of(
    bag: &Path,
    detector: &Detector,
    pseudo: Option<&DetectionFile>,
    score: bool,
    quiet: bool,
) -> anyhow::Result<BagFrames> {
    let mut out = BagFrames {
        tokens: Vec::new(),
        uncertainty: Vec::new(),
    };
    let mut encoder = detector.encoder();
    let options = DecodeOptions::default();
    let bar = super::progress_bar(
        quiet || !score,
        0,
        "uncertainty [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
    );
    let bag_error = for_each_frame(
        bag,
        |n| bar.set_length(n),
        |frame| {
            let token = DetectionFile::token(frame.stamp_ns);
            if score {
                let features = encoder.encode(&frame);
                let detections = detector.detect(&features, &options);
                let labels: Option<Vec<TrainBox>> = pseudo.map(|p| {
                    p.results.get(&token).map_or_else(Vec::new, |boxes| {
                        boxes
                            .iter()
                            .filter(|b| b.detection_name == VEHICLE)
                            .map(TrainBox::from_detection)
                            .collect()
                    })
                });
                out.uncertainty
                    .push(uncertainty(&detections, labels.as_deref()));
            }
            out.tokens.push(token);
            bar.inc(1);
            Ok(())
        },
    )?;
    bar.finish_and_clear();
    if let Some(e) = bag_error {
        tracing::warn!(bag = %bag.display(), error = %e, "bag damaged: choosing among the frames before the damage");
    }
    Ok(out)
}
