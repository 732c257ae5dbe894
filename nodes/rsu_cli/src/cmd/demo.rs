//! `rsu demo`: the one-command main job on the embedded default. Simulates the default crossing,
//! labels it with every discovery method, evaluates each against the simulator's ground truth,
//! prints the comparison table and writes a rendered frame.
//!
//! Everything goes under `--out` (default `out/demo`): `sim/` (bag, gt.json, site.yaml),
//! `labels/<method>/labels.json`, `results.json` (the table as JSON) and `bev.png`.

use std::path::PathBuf;

use anyhow::Context as _;
use rsu_perception::eval::EvalResult;
use rsu_perception::eval::mot::MotResult;
use serde_json::json;

use super::label::{self, Method};
use super::{eval, simulate};

/// Arguments of `rsu demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Output directory (re-created parts: sim/, labels/, results.json, bev.png).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Scenario to simulate (a shipped name or a YAML file).
    #[arg(long, default_value = rsu_perception::sim::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Simulated duration, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    /// Simulator seed.
    #[arg(long, default_value_t = rsu_perception::sim::DEFAULT_SEED)]
    pub seed: u64,
    /// Evaluation range from the site origin, metres.
    #[arg(long, default_value_t = 50.0)]
    pub range_m: f64,
}

/// One row of the table.
#[derive(Debug, Clone)]
pub struct Row {
    /// Method name.
    pub method: &'static str,
    /// Its evaluation.
    pub result: EvalResult,
    /// Median per-frame time (discovery, tracking, online refinement), milliseconds.
    pub median_ms: f64,
    /// CLEAR MOT of the tracking methods' labels (they carry track ids).
    pub mot: Option<MotResult>,
}

/// The table `rsu demo` prints.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<19} {:>6} {:>6} {:>6} {:>7} {:>6} {:>8} {:>6} {:>6} {:>9} {:>9} {:>10} {:>8} {:>6} {:>4}\n",
        "method",
        "mAP",
        "NDS",
        "NDS-A",
        "ATE[m]",
        "ASE",
        "AOE[rad]",
        "AVE",
        "AAE",
        "ATEmov[m]",
        "rec@BEV.3",
        "prec@BEV.3",
        "ms/frame",
        "MOTA",
        "IDS"
    ));
    for r in rows {
        let e = &r.result;
        s.push_str(&format!(
            "{:<19} {:>6.2} {:>6.2} {:>6.2} {:>7.3} {:>6.3} {:>8.3} {:>6.3} {:>6.3} {:>9.3} {:>9.2} {:>10.2} {:>8.1} {:>6} {:>4}\n",
            r.method,
            100.0 * e.map,
            100.0 * e.nds,
            100.0 * e.nds_no_attr,
            e.ate_m,
            e.ase,
            e.aoe_rad,
            e.ave_mps,
            e.aae,
            e.moving.ate_m,
            100.0 * e.recall_bev_iou03,
            100.0 * e.precision_bev_iou03,
            r.median_ms,
            r.mot
                .as_ref()
                .and_then(|m| m.mota)
                .map_or_else(|| "-".to_string(), |v| format!("{:.3}", v)),
            r.mot
                .as_ref()
                .map_or_else(|| "-".to_string(), |m| m.id_switches.to_string()),
        ));
    }
    s
}

/// Runs `rsu demo`.
pub fn run(args: Args) -> anyhow::Result<Vec<Row>> {
    let sim_dir = args.out.join("sim");
    if sim_dir.exists() {
        std::fs::remove_dir_all(&sim_dir)
            .with_context(|| format!("clearing {}", sim_dir.display()))?;
    }
    tracing::info!(scenario = %args.scenario, duration_s = args.duration_s, seed = args.seed, "demo: simulating");
    let sim = simulate::run(simulate::Args {
        scenario: args.scenario.clone(),
        duration_s: args.duration_s,
        seed: args.seed,
        out: sim_dir.clone(),
        point_labels: false,
        compression: "zstd".into(),
    })
    .context("demo: simulating")?;
    let gt = sim_dir.join("gt.json");
    let mut rows = Vec::new();
    for method in Method::ALL {
        let out = args.out.join("labels").join(method.name());
        let render_dir = args.out.join("render");
        let is_default = method == Method::Refined;
        tracing::info!(method = method.name(), "demo: labeling");
        let summary = label::run(label::Args {
            bag: sim_dir.join("bag"),
            out: out.clone(),
            method,
            flow: false,
            fixed_frame: None,
            topics: Vec::new(),
            format: vec!["nuscenes".into()],
            split_seed: 0,
            val_fraction: 0.0,
            site: None,
            max_sync_gap_ms: None,
            roi_range_m: None,
            params_file: Vec::new(),
            ground_warmup_frames: None,
            ground_model: None,
            site_memory: None,
            render: is_default.then(|| render_dir.clone()),
            render_every: (u64::from(sim.frames) / 2).max(1),
            gt: is_default.then(|| gt.clone()),
            quiet: true,
        })
        .with_context(|| format!("demo: labeling with {}", method.name()))?;
        let result = eval::evaluate_files(&gt, &summary.labels_path, args.range_m)
            .with_context(|| format!("demo: evaluating {}", method.name()))?;
        let mot = if matches!(method, Method::Refined | Method::Online | Method::Tracked) {
            Some(
                eval::evaluate_mot_files(&gt, &summary.labels_path, args.range_m)
                    .with_context(|| format!("demo: tracking metrics of {}", method.name()))?,
            )
        } else {
            None
        };
        rows.push(Row {
            method: method.name(),
            result,
            median_ms: summary.discovery_ms[0],
            mot,
        });
    }
    // The rendered middle frame of the default method becomes bev.png.
    let render_dir = args.out.join("render");
    let mut pngs: Vec<PathBuf> = std::fs::read_dir(&render_dir)
        .with_context(|| format!("listing {}", render_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    pngs.sort();
    let bev = args.out.join("bev.png");
    if let Some(p) = pngs.last() {
        std::fs::copy(p, &bev)
            .with_context(|| format!("copying {} to {}", p.display(), bev.display()))?;
    }
    let results: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| json!({"method": r.method, "median_ms_per_frame": r.median_ms, "metrics": r.result, "mot": r.mot}))
        .collect();
    let results_path = args.out.join("results.json");
    std::fs::write(&results_path, serde_json::to_string_pretty(&json!({
        "scenario": args.scenario, "duration_s": args.duration_s, "seed": args.seed, "range_m": args.range_m,
        "rows": results,
    }))?)
    .with_context(|| format!("writing {}", results_path.display()))?;
    println!(
        "\nrsu demo: scenario {}, {} frames, {} sensors, {:.0} m range (simulated in {:.1} s)\n",
        args.scenario,
        sim.frames,
        sim.mean_points_per_frame.len(),
        args.range_m,
        sim.wall_s
    );
    print!("{}", table(&rows));
    println!(
        "\nmAP/NDS/recall/precision in %, errors as nuscenes-devkit defines them. NDS-A leaves out the attribute\n\
         term (5 mAP + 4 TP scores) / 9. Discovery rows estimate neither velocity nor attribute (AVE and AAE\n\
         count fully there); tracked, online and refined label vehicle.moving / stopped / parked.\n\
         Rendered frame: {}\nTable as JSON: {}",
        bev.display(),
        results_path.display()
    );
    Ok(rows)
}
