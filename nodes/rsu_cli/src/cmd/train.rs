//! `rsu train`: trains the BEV detector on bags and the labels `rsu label` wrote for them.
//!
//! Every synchronized frame of each bag with an entry in its labels file is a sample; the last
//! `--val-fraction` of each bag's frames (a contiguous block: neighbouring frames are nearly the
//! same, so a random split would leak) is held out for the validation loss. A checkpoint is saved
//! after every epoch; running the same command again resumes from the last one and trains up to
//! `--epochs` in all.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use rsu_detector::{BevEncoder, Manifest, Sample, TrainBox, TrainConfig, TrainedOn, cpu, load};
use rsu_perception::labels::{DetectionBox, DetectionFile, VEHICLE};

use super::chart::{Series, YAxis, line_chart};
use super::detector::{NetArgs, for_each_frame};

/// Labels scored lower are not trained on, by default: the default method scores short
/// tracklets down to this side of 0.1.
pub const DEFAULT_MIN_SCORE: f64 = 0.1;

/// `rsu train` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bags to train on, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub bags: Vec<PathBuf>,
    /// One labels.json per bag (as `rsu label` writes them), comma-separated, in the same order.
    #[arg(long, value_delimiter = ',', required = true)]
    pub labels: Vec<PathBuf>,
    /// The checkpoint directory (created; an existing checkpoint there is resumed).
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs in all (a resumed run trains the remaining ones).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Frames per optimizer step.
    #[arg(long, default_value_t = 2)]
    pub batch_size: usize,
    /// Peak learning rate (Adam; 50 warm-up steps, then a cosine decay to a tenth).
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    /// Labels with a lower score are not trained on (the default method scores short tracklets
    /// down to this side of 0.1).
    #[arg(long, default_value_t = DEFAULT_MIN_SCORE)]
    pub min_score: f64,
    /// Fraction of each bag's frames (its last ones) held out for the validation loss.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// No random flips and axis swaps of the grid.
    #[arg(long)]
    pub no_augment: bool,
    /// Seed of the initial weights, the shuffles and the flips.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start from this checkpoint's weights (its grid and network; a fresh optimizer and
    /// schedule) instead of random ones: a warm-started self-training round, fine-tuning.
    /// Ignored when --out already holds a checkpoint (that one is resumed).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The grid and network (ignored when resuming or with --init: the checkpoint's are used).
    #[command(flatten)]
    pub net: NetArgs,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Whether a label is trained on: a vehicle scored `min_score` or more, or a ground-truth box
/// (nuScenes GT carries score -1; manual labels for fine-tuning) with points in it, as the
/// evaluation counts GT only where the sensors saw something.
fn trainable(b: &DetectionBox, min_score: f64) -> bool {
    b.detection_name == VEHICLE
        && if b.detection_score < 0.0 {
            b.num_pts != Some(0)
        } else {
            b.detection_score >= min_score
        }
}

/// The samples of one bag: (training, held out, frames without labels).
fn load_bag(
    bag: &Path,
    labels_path: &Path,
    encoder: &mut BevEncoder,
    min_score: f64,
    val_fraction: f64,
) -> anyhow::Result<(Vec<Sample>, Vec<Sample>, usize)> {
    let labels = DetectionFile::read(labels_path)
        .with_context(|| format!("reading --labels {}", labels_path.display()))?;
    encoder.reset();
    let mut samples = Vec::new();
    let mut unlabeled = 0;
    let bag_error = for_each_frame(
        bag,
        |_| {},
        |frame| {
            // Every frame goes through the encoder, so the past-frame planes are right.
            let features = encoder.encode(&frame);
            match labels.results.get(&DetectionFile::token(frame.stamp_ns)) {
                Some(boxes) => samples.push(Sample {
                    features,
                    boxes: boxes
                        .iter()
                        .filter(|b| trainable(b, min_score))
                        .map(TrainBox::from_detection)
                        .collect(),
                }),
                None => unlabeled += 1,
            }
            Ok(())
        },
    )
    .with_context(|| format!("reading --bags {}", bag.display()))?;
    if let Some(e) = bag_error {
        tracing::warn!(bag = %bag.display(), error = %e, "bag damaged: training on the frames before the damage");
    }
    if samples.is_empty() {
        bail!(
            "no frame of {} has labels in {} ({unlabeled} frames read): are they the same recording?",
            bag.display(),
            labels_path.display()
        );
    }
    let val_n = ((samples.len() as f64) * val_fraction).round() as usize;
    let val_n = val_n.min(samples.len().saturating_sub(1));
    let val = samples.split_off(samples.len() - val_n);
    Ok((samples, val, unlabeled))
}

/// Runs `rsu train`.
pub fn run(args: Args) -> anyhow::Result<Manifest> {
    if args.bags.len() != args.labels.len() {
        bail!(
            "--bags has {} entries but --labels {}: give one labels file per bag",
            args.bags.len(),
            args.labels.len()
        );
    }
    anyhow::ensure!(args.epochs >= 1, "--epochs must be at least 1");
    anyhow::ensure!(
        (1..=64).contains(&args.batch_size),
        "--batch-size must be in 1..=64"
    );
    anyhow::ensure!(
        args.learning_rate.is_finite() && args.learning_rate > 0.0,
        "--learning-rate must be > 0"
    );
    anyhow::ensure!(
        (0.0..0.9).contains(&args.val_fraction),
        "--val-fraction must be in 0..0.9"
    );
    let device = cpu().autodiff();
    let resumed = Manifest::exists(&args.out);
    let (net, mut manifest) = if resumed {
        let (net, mut m) = load(&args.out, &device)
            .with_context(|| format!("resuming the checkpoint in {}", args.out.display()))?;
        let given: Vec<(String, String)> = args
            .bags
            .iter()
            .zip(&args.labels)
            .map(|(b, l)| (b.display().to_string(), l.display().to_string()))
            .collect();
        let had: Vec<(String, String)> = m
            .trained_on
            .iter()
            .map(|t| (t.bag.clone(), t.labels.clone()))
            .collect();
        if given != had {
            bail!(
                "{} holds a checkpoint trained on other bags or labels ({had:?}): use a new --out",
                args.out.display()
            );
        }
        if m.epochs_done >= args.epochs {
            tracing::info!(
                epochs = m.epochs_done,
                "checkpoint already trained for --epochs"
            );
        }
        m.epochs_planned = args.epochs.max(m.epochs_done);
        (net, m)
    } else {
        let (net, grid, model) = match &args.init {
            Some(init) => {
                let (net, m) =
                    load(init, &device).with_context(|| format!("--init {}", init.display()))?;
                (net, m.grid, m.model)
            }
            None => {
                let (grid, model) = args.net.resolve()?;
                // --seed covers the initial weights too (burn draws them from the backend's RNG,
                // unseeded otherwise: two identical runs started from different weights).
                device.seed(args.seed);
                (rsu_detector::Net::new(&model, &device), grid, model)
            }
        };
        let m = Manifest {
            format: rsu_detector::FORMAT.into(),
            grid,
            model,
            train: TrainConfig {
                batch_size: args.batch_size,
                learning_rate: args.learning_rate,
                min_score: args.min_score,
                augment: !args.no_augment,
                seed: args.seed,
            },
            epochs_planned: args.epochs,
            epochs_done: 0,
            steps_done: 0,
            trained_on: Vec::new(),
            history: Vec::new(),
            calibration: None,
            initialized_from: args.init.as_ref().map(|p| p.display().to_string()),
            optimizer_steps: None,
        };
        (net, m)
    };

    let t = Instant::now();
    let mut encoder = BevEncoder::new(manifest.grid);
    let (mut train_set, mut val_set) = (Vec::new(), Vec::new());
    let mut trained_on = Vec::new();
    for (bag, labels) in args.bags.iter().zip(&args.labels) {
        let (tr, va, unlabeled) = load_bag(
            bag,
            labels,
            &mut encoder,
            manifest.train.min_score,
            args.val_fraction,
        )?;
        let boxes = tr.iter().map(|s| s.boxes.len()).sum();
        tracing::info!(
            bag = %bag.display(),
            train_frames = tr.len(),
            val_frames = va.len(),
            unlabeled_frames = unlabeled,
            boxes,
            "samples loaded"
        );
        trained_on.push(TrainedOn {
            bag: bag.display().to_string(),
            labels: labels.display().to_string(),
            train_frames: tr.len(),
            val_frames: va.len(),
            boxes,
        });
        train_set.extend(tr);
        val_set.extend(va);
    }
    if resumed
        && trained_on
            .iter()
            .map(|t| t.train_frames)
            .ne(manifest.trained_on.iter().map(|t| t.train_frames))
    {
        bail!("the bags or labels changed since the checkpoint was written: use a new --out");
    }
    manifest.trained_on = trained_on;
    tracing::info!(
        seconds = format!("{:.1}", t.elapsed().as_secs_f64()),
        frames = train_set.len(),
        "features computed"
    );

    let bar = super::progress_bar(
        args.quiet,
        0,
        "{msg} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta}",
    );
    let started = Instant::now();
    let first_step = manifest.steps_done;
    let net = rsu_detector::train(
        net,
        &mut manifest,
        &args.out,
        &train_set,
        &val_set,
        &device,
        |p| {
            bar.set_length(p.steps as u64);
            bar.set_position(p.step as u64);
            bar.set_message(format!("epoch {} loss {:.3}", p.epoch, p.loss));
        },
    )
    .context("training")?;
    bar.finish_and_clear();
    drop(net);
    let steps = manifest.steps_done - first_step;
    let secs = started.elapsed().as_secs_f64();
    render_curves(&manifest, &args.out.join("loss.png"))?;
    if let Some(last) = manifest.history.last() {
        println!(
            "trained {} epochs ({} steps, {:.0} ms/step) on {} frames: loss {:.4} -> {:.4}, val {}; checkpoint {}",
            manifest.epochs_done,
            manifest.steps_done,
            if steps > 0 {
                1e3 * secs / steps as f64
            } else {
                0.0
            },
            train_set.len(),
            manifest.history.first().map_or(f64::NAN, |h| h.train_loss),
            last.train_loss,
            last.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
            args.out.display()
        );
    }
    Ok(manifest)
}

/// The training and validation loss per epoch as a PNG (log scale).
fn render_curves(m: &Manifest, path: &Path) -> anyhow::Result<()> {
    let epoch = |h: &rsu_detector::EpochRecord| h.epoch as f64;
    let series = [
        Series {
            name: "train".into(),
            colour: [70, 140, 255],
            points: m.history.iter().map(|h| (epoch(h), h.train_loss)).collect(),
        },
        Series {
            name: "val".into(),
            colour: [255, 150, 40],
            points: m
                .history
                .iter()
                .filter_map(|h| h.val_loss.map(|v| (epoch(h), v)))
                .collect(),
        },
    ];
    line_chart(
        path,
        "loss per epoch",
        &format!("epochs 1..{}", m.history.len()),
        (1.0, m.history.len().max(2) as f64),
        YAxis::Log,
        &series,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trains_on_scored_labels_and_on_ground_truth_the_sensors_saw() {
        let b = |name: &str, score: f64, num_pts: Option<u32>| DetectionBox {
            sample_token: "1".into(),
            translation: [0.0; 3],
            size: [1.8, 4.5, 1.5],
            rotation: [1.0, 0.0, 0.0, 0.0],
            velocity: [0.0; 2],
            detection_name: name.into(),
            detection_score: score,
            attribute_name: String::new(),
            track_id: None,
            num_pts,
            category: None,
            heading_source: None,
        };
        assert!(trainable(&b(VEHICLE, 0.5, None), 0.1));
        assert!(!trainable(&b(VEHICLE, 0.05, None), 0.1));
        assert!(!trainable(&b("pedestrian", 0.9, None), 0.1));
        // Ground truth (score -1): kept unless it is known to hold no point.
        assert!(trainable(&b(VEHICLE, -1.0, Some(12)), 0.1));
        assert!(trainable(&b(VEHICLE, -1.0, None), 0.1));
        assert!(!trainable(&b(VEHICLE, -1.0, Some(0)), 0.1));
    }
}
