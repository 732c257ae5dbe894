//! Criterion benchmarks of the detector's per-frame inference stages on the default grid and on
//! smaller ones: pillar features (swept over the points per frame), the network's forward pass
//! and peak decoding with rotated NMS (swept over the grid), and one training step. Untrained
//! weights cost the same as trained ones; decoding runs on a heatmap with a fixed number of peaks.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rsu_detector::{
    BevEncoder, DecodeOptions, Detector, FEATURES, FORMAT, GridSpec, Manifest, ModelConfig, Net,
    REGRESSION, TrainConfig, cpu, decode,
};
use std::hint::black_box;

/// Seed of the benchmark clouds.
const CLOUD_SEED: u64 = 19;
/// Peaks planted in the decoding benchmark's heatmap (a busy crossing's vehicles).
const PEAKS: usize = 60;

fn cloud(n: usize, range_m: f32) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(CLOUD_SEED);
    (0..n)
        .map(|_| {
            [
                rng.gen_range(-range_m..range_m),
                rng.gen_range(-range_m..range_m),
                rng.gen_range(-0.2..3.0),
            ]
        })
        .collect()
}

fn grid(cells: usize) -> GridSpec {
    GridSpec {
        cell_m: 0.8,
        range_m: 0.4 * cells as f32,
        ..GridSpec::default()
    }
}

fn manifest(g: GridSpec) -> Manifest {
    Manifest {
        format: FORMAT.into(),
        grid: g,
        model: ModelConfig::default(),
        train: TrainConfig {
            batch_size: 2,
            learning_rate: 1e-3,
            min_score: 0.1,
            augment: true,
            seed: 0,
        },
        epochs_planned: 1,
        epochs_done: 0,
        steps_done: 0,
        trained_on: Vec::new(),
        history: Vec::new(),
        calibration: None,
        initialized_from: None,
        optimizer_steps: None,
    }
}

fn bench_features(c: &mut Criterion) {
    let mut group = c.benchmark_group("detector_features_128");
    for n in [20_000usize, 80_000, 160_000] {
        let points = cloud(n, 51.2);
        let mut enc = BevEncoder::new(grid(128));
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &points, |b, p| {
            b.iter(|| {
                let f = enc.encode_points(p.iter().copied());
                black_box(f.iter().sum::<f32>())
            })
        });
    }
    group.finish();
}

fn bench_forward(c: &mut Criterion) {
    let mut group = c.benchmark_group("detector_forward_and_decode");
    group.sample_size(20);
    for cells in [64usize, 128] {
        let m = manifest(grid(cells));
        let det = Detector::from_net(&Net::new(&m.model, &cpu()), m.clone());
        let features =
            BevEncoder::new(m.grid).encode_points(cloud(80_000, m.grid.range_m).into_iter());
        group.throughput(Throughput::Elements((cells * cells) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(cells), &features, |b, f| {
            b.iter(|| black_box(det.detect(f, &DecodeOptions::default()).len()))
        });
    }
    group.finish();
}

fn bench_decode(c: &mut Criterion) {
    let g = grid(128);
    let m = 64;
    let mut rng = ChaCha8Rng::seed_from_u64(CLOUD_SEED);
    let mut heatmap = vec![0.01f32; m * m];
    let mut regression = vec![0f32; REGRESSION * m * m];
    for _ in 0..PEAKS {
        let i = rng.gen_range(0..m * m);
        heatmap[i] = rng.gen_range(0.1..1.0);
        regression[3 * m * m + i] = 4.5f32.ln();
        regression[4 * m * m + i] = 1.8f32.ln();
        regression[5 * m * m + i] = 1.5f32.ln();
        regression[7 * m * m + i] = 1.0;
    }
    c.bench_function("detector_decode_64x64_60_peaks", |b| {
        b.iter(|| black_box(decode(&g, 2, &heatmap, &regression, &DecodeOptions::default()).len()))
    });
}

fn bench_train_step(c: &mut Criterion) {
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::prelude::*;
    let device = cpu().autodiff();
    let m = manifest(grid(128));
    let n = m.grid.cells();
    let out = n / m.model.out_stride;
    let mut group = c.benchmark_group("detector_train_step_128");
    group.sample_size(10);
    let x = Tensor::<4>::zeros([2, FEATURES, n, n], &device);
    let y = Tensor::<4>::zeros([2, 1 + REGRESSION, out, out], &device);
    let mut net = Some(Net::new(&m.model, &device));
    let mut optim = AdamConfig::new().init();
    group.bench_function("batch_2", |b| {
        b.iter(|| {
            let model = net.take().expect("net");
            let loss = (model.forward(x.clone()) - y.clone()).abs().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            net = Some(optim.step(1e-4, model, grads));
        })
    });
    group.finish();
}

criterion_group!(
    benches,
    bench_features,
    bench_forward,
    bench_decode,
    bench_train_step
);
criterion_main!(benches);
