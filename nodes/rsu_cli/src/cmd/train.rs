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
use rsu_perception::labels::{DetectionFile, VEHICLE};
use rsu_perception::render::{Canvas, Rgb};

use super::detector::{NetArgs, for_each_frame};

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
    #[arg(long, default_value_t = 0.1)]
    pub min_score: f64,
    /// Fraction of each bag's frames (its last ones) held out for the validation loss.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// No random flips and axis swaps of the grid.
    #[arg(long)]
    pub no_augment: bool,
    /// Seed of the shuffles and flips.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The grid and network (ignored when resuming: the checkpoint's are used).
    #[command(flatten)]
    pub net: NetArgs,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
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
                        .filter(|b| b.detection_name == VEHICLE && b.detection_score >= min_score)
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
pub fn run(args: Args) -> anyhow::Result<()> {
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
        let (grid, model) = args.net.resolve()?;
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
        };
        (rsu_detector::Net::new(&model, &device), m)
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
    Ok(())
}

/// The training and validation loss per epoch as a PNG (log scale).
fn render_curves(m: &Manifest, path: &Path) -> anyhow::Result<()> {
    const W: u32 = 640;
    const H: u32 = 360;
    const MARGIN: f64 = 40.0;
    const TRAIN: Rgb = [70, 140, 255];
    const VAL: Rgb = [255, 150, 40];
    let mut c = Canvas::new(W, H, [255, 255, 255]);
    let values: Vec<f64> = m
        .history
        .iter()
        .flat_map(|h| std::iter::once(h.train_loss).chain(h.val_loss))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if values.is_empty() {
        return Ok(());
    }
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min).ln();
    let hi = values
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .ln();
    let span = (hi - lo).max(1e-6);
    let n = m.history.len().max(2) - 1;
    let px = |i: usize, v: f64| {
        (
            MARGIN + (f64::from(W) - 2.0 * MARGIN) * i as f64 / n as f64,
            f64::from(H) - MARGIN - (f64::from(H) - 2.0 * MARGIN) * (v.ln() - lo) / span,
        )
    };
    let axis: Rgb = [0, 0, 0];
    c.line(
        (MARGIN, f64::from(H) - MARGIN),
        (f64::from(W) - MARGIN, f64::from(H) - MARGIN),
        1,
        axis,
    );
    c.line((MARGIN, MARGIN), (MARGIN, f64::from(H) - MARGIN), 1, axis);
    for (series, colour) in [(0, TRAIN), (1, VAL)] {
        let pts: Vec<(f64, f64)> = m
            .history
            .iter()
            .enumerate()
            .filter_map(|(i, h)| {
                let v = if series == 0 {
                    Some(h.train_loss)
                } else {
                    h.val_loss
                };
                v.filter(|v| *v > 0.0).map(|v| px(i, v))
            })
            .collect();
        for w in pts.windows(2) {
            c.line(w[0], w[1], 2, colour);
        }
        for p in &pts {
            c.circle(*p, 3.0, colour);
        }
    }
    c.text(
        MARGIN as i64,
        10,
        "loss per epoch (log): train blue, val orange",
        2,
        axis,
    );
    c.text(
        MARGIN as i64,
        i64::from(H) - 25,
        &format!(
            "epochs 1..{}  loss {:.3}..{:.3}",
            m.history.len(),
            lo.exp(),
            hi.exp()
        ),
        2,
        axis,
    );
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}
