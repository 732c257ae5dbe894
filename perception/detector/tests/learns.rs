//! The detector learns: on synthetic scenes (box-shaped point clusters on a flat ground), a
//! small net trained for a few hundred steps finds held-out boxes, a saved checkpoint gives
//! the same detections after loading, and a run resumed from its checkpoint trains as the
//! uninterrupted one.

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rsu_detector::{
    BevEncoder, DecodeOptions, Detector, FORMAT, GridSpec, Manifest, ModelConfig, Net, Sample,
    TrainBox, TrainConfig, cpu, load, train,
};

const SEED: u64 = 7;

fn grid() -> GridSpec {
    GridSpec {
        range_m: 12.8,
        cell_m: 0.8,
        past_frames: 0,
    }
}

/// A scene of 1-3 cars at random places and headings: points on their sides and roof, and
/// ground points everywhere.
fn scene(rng: &mut ChaCha8Rng) -> (Vec<[f32; 3]>, Vec<TrainBox>) {
    let mut points = Vec::new();
    for _ in 0..1500 {
        points.push([rng.gen_range(-12.8..12.8), rng.gen_range(-12.8..12.8), 0.0]);
    }
    let mut boxes: Vec<TrainBox> = Vec::new();
    for _ in 0..rng.gen_range(1..=3) {
        let b = TrainBox {
            center_m: [rng.gen_range(-9.0..9.0), rng.gen_range(-9.0..9.0), 0.75],
            size_m: [4.4, 1.8, 1.5],
            yaw_rad: rng.gen_range(-3.1..3.1),
            velocity_mps: [0.0, 0.0],
        };
        let far = boxes
            .iter()
            .all(|o| (o.center_m[0] - b.center_m[0]).hypot(o.center_m[1] - b.center_m[1]) > 6.0);
        if !far {
            continue;
        }
        let (s, c) = b.yaw_rad.sin_cos();
        for _ in 0..300 {
            let u = rng.gen_range(-0.5f32..0.5) * b.size_m[0];
            let v = rng.gen_range(-0.5f32..0.5) * b.size_m[1];
            let z = rng.gen_range(0.2f32..1.5);
            points.push([
                b.center_m[0] + c * u - s * v,
                b.center_m[1] + s * u + c * v,
                z,
            ]);
        }
        boxes.push(b);
    }
    (points, boxes)
}

fn samples(n: usize, rng: &mut ChaCha8Rng) -> Vec<Sample> {
    let mut enc = BevEncoder::new(grid());
    (0..n)
        .map(|_| {
            let (pts, boxes) = scene(rng);
            Sample {
                features: enc.encode_points(pts.iter().copied()),
                boxes,
            }
        })
        .collect()
}

fn manifest(epochs: usize) -> Manifest {
    Manifest {
        format: FORMAT.into(),
        grid: grid(),
        model: ModelConfig {
            width: 8,
            out_stride: 1,
        },
        train: TrainConfig {
            batch_size: 4,
            learning_rate: 3e-3,
            min_score: 0.0,
            augment: true,
            seed: SEED,
        },
        epochs_planned: epochs,
        epochs_done: 0,
        steps_done: 0,
        trained_on: Vec::new(),
        history: Vec::new(),
        calibration: None,
        initialized_from: None,
        optimizer_steps: None,
    }
}

#[test]
fn finds_held_out_boxes_after_training_and_after_reloading() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let train_set = samples(64, &mut rng);
    let held_out = samples(16, &mut rng);
    let dir = tempfile::tempdir().expect("tempdir");
    let device = cpu().autodiff();
    let mut m = manifest(12);
    let net = Net::new(&m.model, &device);
    let net = train(
        net,
        &mut m,
        dir.path(),
        &train_set,
        &held_out,
        &device,
        |_| {},
    )
    .expect("training");
    assert_eq!(m.epochs_done, 12);
    assert_eq!(m.steps_done, 12 * 16);
    let first = &m.history[0];
    let last = m.history.last().expect("history");
    assert!(
        last.train_loss < 0.5 * first.train_loss,
        "loss {} -> {}",
        first.train_loss,
        last.train_loss
    );
    assert!(last.val_loss.expect("val") < first.val_loss.expect("val"));

    // The calibration was fitted on the held-out frames and keeps the ranking.
    let platt = m.calibration.expect("calibrated");
    assert!(platt.samples >= 16 && platt.positives > 0, "{platt:?}");
    // Held-out recall: a detection within 1 m of every box, and few extra ones.
    let detector = Detector::from_net(&net, m.clone());
    let options = DecodeOptions {
        score_threshold: 0.3,
        ..DecodeOptions::default()
    };
    let (mut found, mut total, mut extra) = (0, 0, 0);
    let mut all = Vec::new();
    for s in &held_out {
        let d = detector.detect(&s.features, &options);
        total += s.boxes.len();
        let hits = s
            .boxes
            .iter()
            .filter(|b| {
                d.iter().any(|x| {
                    (x.center_m[0] - b.center_m[0]).hypot(x.center_m[1] - b.center_m[1]) < 1.0
                })
            })
            .count();
        found += hits;
        extra += d.len().saturating_sub(hits);
        all.push(d);
    }
    assert!(found * 10 >= total * 8, "found {found} of {total}");
    assert!(extra * 5 <= total, "{extra} extra boxes for {total}");

    // The saved checkpoint detects the same boxes.
    let loaded = Detector::load(dir.path()).expect("load");
    // (The history's floats round-trip through JSON to the last digit or so.)
    let lm = loaded.manifest();
    assert_eq!(
        (lm.grid, lm.model, lm.steps_done),
        (m.grid, m.model, m.steps_done)
    );
    assert_eq!(lm.history.len(), m.history.len());
    for (s, d) in held_out.iter().zip(&all) {
        let e = loaded.detect(&s.features, &options);
        assert_eq!(e.len(), d.len());
        for (a, b) in d.iter().zip(&e) {
            assert!(
                (a.score - b.score).abs() < 1e-4 && (a.center_m[0] - b.center_m[0]).abs() < 1e-3
            );
        }
    }
}

#[test]
fn a_checkpoint_with_other_weights_is_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let device = cpu();
    let m = manifest(1);
    rsu_detector::save(dir.path(), &Net::new(&m.model, &device), &m).expect("save");
    // The manifest now says a wider net than the weights hold.
    let mut wider = m.clone();
    wider.model.width = 16;
    let text = serde_json::to_string(&wider).expect("json");
    std::fs::write(dir.path().join("checkpoint.json"), text).expect("write");
    let e = Detector::load(dir.path()).expect_err("mismatch");
    assert!(e.to_string().contains("model.safetensors"), "{e}");
    std::fs::write(dir.path().join("checkpoint.json"), "{}").expect("write");
    let e = Detector::load(dir.path()).expect_err("not ours");
    assert!(
        e.to_string().contains("not an rsu detector checkpoint"),
        "{e}"
    );
}

/// Every float parameter of `net`, in module order.
fn weights(net: &Net) -> Vec<f32> {
    struct Collect(Vec<f32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.extend(
                param
                    .val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 weights"),
            );
        }
    }
    let mut c = Collect(Vec::new());
    net.visit(&mut c);
    c.0
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn a_resumed_run_continues_adams_moments() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let train_set = samples(16, &mut rng);
    let device = cpu().autodiff();
    // One set of initial weights for every run. Eight steps in all, inside the 50-step warm-up,
    // so the learning rate does not depend on how many epochs a run plans.
    let init = tempfile::tempdir().expect("tempdir");
    let m = manifest(2);
    rsu_detector::save(init.path(), &Net::new(&m.model, &device), &m).expect("save");
    let run = |dir: &std::path::Path, from: &std::path::Path, epochs: usize| {
        let (net, mut m) = load(from, &device).expect("load");
        m.epochs_planned = epochs;
        let net = train(net, &mut m, dir, &train_set, &[], &device, |_| {}).expect("train");
        (weights(&net), m)
    };

    // Two epochs at once.
    let whole = tempfile::tempdir().expect("tempdir");
    let (straight, _) = run(whole.path(), init.path(), 2);
    // One epoch, then the run resumed from its checkpoint for the second.
    let split = tempfile::tempdir().expect("tempdir");
    let (_, first) = run(split.path(), init.path(), 1);
    assert_eq!(first.optimizer_steps, Some(4), "{first:?}");
    assert!(split.path().join("optimizer.bpk").is_file());
    let (resumed, m) = run(split.path(), split.path(), 2);
    assert_eq!((m.epochs_done, m.steps_done), (2, 8));
    // The same without the saved state: the moments start afresh and the weights differ.
    let lost = tempfile::tempdir().expect("tempdir");
    run(lost.path(), init.path(), 1);
    std::fs::remove_file(lost.path().join("optimizer.bpk")).expect("rm");
    let (fresh, _) = run(lost.path(), lost.path(), 2);

    let (kept, reset) = (
        max_abs_diff(&straight, &resumed),
        max_abs_diff(&straight, &fresh),
    );
    eprintln!(
        "largest weight difference from the uninterrupted run: resumed {kept:e}, fresh moments {reset:e}"
    );
    assert!(kept < 1e-5, "resumed run differs by {kept}");
    assert!(
        reset > 100.0 * kept.max(1e-7),
        "fresh moments differ by {reset} only"
    );
}
