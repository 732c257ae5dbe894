//! PointCloud2 codec throughput on a full Ouster OS1-64 frame (64 x 1024 points, 48-byte layout, 3.1 MB).
//!
//! Target (issue: Foundation item 4): decoding to xyz + intensity in under 1 ms on the project machine.
//! Run: `cargo bench -p rsu_msgs --bench pointcloud2`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rsu_msgs::pointcloud2::{Cloud, DecodeOptions, Decoder, decode, encode_ouster};
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::std_msgs::Header;

/// Seed of the synthetic frame.
const SEED: u64 = 0x05_1064;
/// Beams of an OS1-64.
const ROWS: u32 = 64;
/// Columns per revolution in 1024x10 mode.
const COLS: u32 = 1024;
/// Share of no-return pixels (written as all-zero points, as the driver does).
const NO_RETURN_FRACTION: f64 = 0.1;

/// A 64 x 1024 frame: ranges 1..120 m over the beam's elevation, ~10% no-returns.
fn ouster_frame() -> PointCloud2 {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let n = (ROWS * COLS) as usize;
    let mut cloud = Cloud::with_capacity(n, true, true, true);
    for row in 0..ROWS {
        let elevation = (16.6 - 33.2 * f64::from(row) / f64::from(ROWS - 1)).to_radians();
        for col in 0..COLS {
            let azimuth = std::f64::consts::TAU * f64::from(col) / f64::from(COLS);
            let p = if rng.gen_bool(NO_RETURN_FRACTION) {
                [0.0; 3]
            } else {
                let r: f64 = rng.gen_range(1.0..120.0);
                [
                    (r * elevation.cos() * azimuth.cos()) as f32,
                    (r * elevation.cos() * azimuth.sin()) as f32,
                    (r * elevation.sin()) as f32,
                ]
            };
            cloud.xyz.push(p);
            cloud.intensity.push(rng.gen_range(0.0..3000.0));
            cloud.ring.push(row as u16);
            cloud.time_offset_ns.push(col * 97_656);
        }
    }
    encode_ouster(&cloud, Header::default(), ROWS, COLS).expect("encode the synthetic frame")
}

/// Sum of coordinates and intensities: a checksum that keeps every decoded value live.
fn checksum(c: &Cloud) -> f64 {
    let xyz: f64 = c.xyz.iter().map(|p| f64::from(p[0] + p[1] + p[2])).sum();
    xyz + c.intensity.iter().map(|v| f64::from(*v)).sum::<f64>()
}

fn bench_codec(c: &mut Criterion) {
    let msg = ouster_frame();
    let mut group = c.benchmark_group("pointcloud2_ouster_64x1024");
    group.throughput(Throughput::Bytes(msg.data.len() as u64));

    let mut decoder = Decoder::new(DecodeOptions::xyz_intensity());
    let (reference, _) = decoder.decode(&msg).expect("decode");
    let expected = checksum(&reference);
    group.bench_function("decode_xyz_intensity_cached_layout", |b| {
        b.iter(|| {
            let (cloud, stats) = decoder.decode(black_box(&msg)).expect("decode");
            assert_eq!(stats.total_points, (ROWS * COLS) as usize);
            black_box(cloud)
        })
    });
    group.bench_function("decode_xyz_intensity_resolve_each_frame", |b| {
        b.iter(|| {
            black_box(decode(black_box(&msg), DecodeOptions::xyz_intensity()).expect("decode"))
        })
    });
    group.bench_function("decode_all_channels", |b| {
        b.iter(|| black_box(decode(black_box(&msg), DecodeOptions::default()).expect("decode")))
    });
    let full = decode(&msg, DecodeOptions::default()).expect("decode").0;
    assert_eq!(checksum(&full), expected, "generic and fast paths agree");
    group.bench_function("encode_ouster", |b| {
        b.iter(|| {
            black_box(
                encode_ouster(black_box(&full), Header::default(), ROWS, COLS).expect("encode"),
            )
        })
    });
    group.finish();
}

criterion_group!(benches, bench_codec);
criterion_main!(benches);
