//! Refinement on the simulated crossing over several seeds: one row per seed and label set
//! (discovery alone, online and offline refinement), then the mean of each, and the offline
//! change against discovery averaged over the seeds.
//!
//! One recording's figures move by a few hundredths when a change tips one track's alignment;
//! the mean over seeds says whether a change helps. Each seed simulates 10 s (100 frames) and
//! runs discovery, tracking and both refinements in-process, as `tests/refine_sim.rs` does.
//!
//! ```text
//! cargo run --release -p rsu_perception --example refine_seeds -- [SEED ...]
//! ```
//! Without seeds: the default seed and 1 to 4.

use std::error::Error;
use std::time::Instant;

use rsu_perception::discovery::DiscoveryParams;
use rsu_perception::eval::{EvalConfig, EvalResult, evaluate};
use rsu_perception::refine::{PipelineParams, RefineParams};
use rsu_perception::sim::{DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator};
use rsu_perception::sim_pipeline::run_simulated;
use rsu_perception::track::TrackerParams;

/// Frames per seed (10 s at 10 Hz).
const FRAMES: usize = 100;
/// Evaluation range from the site origin, metres (as `rsu demo`).
const EVAL_RANGE_M: f64 = 50.0;
/// Discovery's ROI, metres.
const ROI_RANGE_M: f32 = 60.0;
/// The label sets, in row order.
const SETS: [&str; 3] = ["discovery", "online", "offline"];

/// NDS, mAP, ATE, ASE, AOE, AVE of one evaluation.
fn figures(r: &EvalResult) -> [f64; 6] {
    [r.nds, r.map, r.ate_m, r.ase, r.aoe_rad, r.ave_mps]
}

fn run_seed(seed: u64) -> Result<[[f64; 6]; 3], Box<dyn Error>> {
    let scenario = Scenario::load(DEFAULT_SCENARIO)?;
    let mut sim = Simulator::new(scenario, seed)?;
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
    let (gt, res) = run_simulated(&mut sim, FRAMES, &params, &mut || 0.0)?;
    let cfg = EvalConfig {
        range_m: EVAL_RANGE_M,
        ..EvalConfig::default()
    };
    let eval =
        |pred| -> Result<[f64; 6], Box<dyn Error>> { Ok(figures(&evaluate(&gt, pred, &cfg)?)) };
    Ok([
        eval(&res.discovery)?,
        eval(&res.online)?,
        eval(&res.offline)?,
    ])
}

fn row(label: &str, set: &str, f: &[f64; 6]) {
    println!(
        "{label:>10} {set:<10} {:>6.2} {:>6.2} {:>6.3} {:>6.3} {:>6.3} {:>6.3}",
        100.0 * f[0],
        100.0 * f[1],
        f[2],
        f[3],
        f[4],
        f[5]
    );
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().map_err(|e| format!("seed {a:?}: {e}")))
        .collect::<Result<_, String>>()?;
    let seeds = if args.is_empty() {
        vec![DEFAULT_SEED, 1, 2, 3, 4]
    } else {
        args
    };
    let start = Instant::now();
    let mut all: Vec<[[f64; 6]; 3]> = Vec::new();
    for (i, seed) in seeds.iter().enumerate() {
        all.push(run_seed(*seed)?);
        let elapsed = start.elapsed().as_secs_f64();
        let eta = elapsed / (i + 1) as f64 * (seeds.len() - i - 1) as f64;
        eprintln!(
            "seed {seed}: {} of {} done, {elapsed:.0} s elapsed, ETA {eta:.0} s",
            i + 1,
            seeds.len()
        );
    }
    println!(
        "\n{:>10} {:<10} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}",
        "seed", "labels", "NDS", "mAP", "ATE", "ASE", "AOE", "AVE"
    );
    for (seed, sets) in seeds.iter().zip(&all) {
        for (set, f) in SETS.iter().zip(sets) {
            row(&seed.to_string(), set, f);
        }
    }
    let n = all.len() as f64;
    for (k, set) in SETS.iter().enumerate() {
        let mut mean = [0.0; 6];
        for sets in &all {
            for (m, v) in mean.iter_mut().zip(sets[k]) {
                *m += v / n;
            }
        }
        row("mean", set, &mean);
    }
    // Offline against discovery, per seed, then averaged.
    let mut change = [0.0; 6];
    for sets in &all {
        for (c, (off, disc)) in change.iter_mut().zip(sets[2].iter().zip(&sets[0])) {
            *c += 100.0 * (off / disc - 1.0) / n;
        }
    }
    println!(
        "\noffline vs discovery, mean over {} seeds: NDS {:+.1}%, mAP {:+.1}%, ATE {:+.1}%, \
         ASE {:+.1}%, AOE {:+.1}%, AVE {:+.1}%",
        all.len(),
        change[0],
        change[1],
        change[2],
        change[3],
        change[4],
        change[5]
    );
    Ok(())
}
