//! `rsu render --bag PATH --out FILE.png [--frame N | --stamp NS] [--gt GT.json] [--pred LABELS.json]`:
//! a bird's-eye PNG of one synchronized frame of a bag, points in the site frame coloured by height
//! or by sensor, ground-truth boxes (green) and predicted boxes (red) with heading marks, a scale bar
//! and the evaluation range circle.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use rsu_perception::discovery::SyncFrame;
use rsu_perception::labels::{DetectionFile, VEHICLE};
use rsu_perception::render::{BevBox, BevScene, BevView, PointColouring, render_bev};

use rsu_pipeline::{BagSource, BagSourceOptions, FrameAssembler, for_each_frame};

use super::label::{bev_box, frame_points};

/// Arguments of `rsu render`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A rosbag2 bag (directory, .mcap or .db3).
    #[arg(long)]
    pub bag: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Index of the synchronized frame to draw (0 = first).
    #[arg(long, default_value_t = 0, conflicts_with = "stamp")]
    pub frame: usize,
    /// Draw the frame with this stamp (sample token, nanoseconds) instead.
    #[arg(long)]
    pub stamp: Option<i64>,
    /// Ground truth to draw (nuScenes JSON; vehicles only).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Predictions or labels to draw (nuScenes JSON).
    #[arg(long)]
    pub pred: Option<PathBuf>,
    /// Point colouring: height or sensor.
    #[arg(long, default_value = "height", value_parser = ["height", "sensor"])]
    pub colour: String,
    /// Radius of the range circle around the site origin, metres (0: none).
    #[arg(long, default_value_t = 50.0)]
    pub range_m: f64,
    /// Half the side of the square shown, metres.
    #[arg(long, default_value_t = 60.0)]
    pub half_extent_m: f64,
    /// Image side, pixels.
    #[arg(long, default_value_t = 1200)]
    pub size_px: u32,
    /// Sensor topics (default: every PointCloud2 topic).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Site description overriding /tf_static (as `rsu simulate` writes site.yaml).
    #[arg(long)]
    pub site: Option<PathBuf>,
    /// The fixed (site) frame (default: root of /tf_static).
    #[arg(long)]
    pub fixed_frame: Option<String>,
}

/// Runs `rsu render`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.size_px >= 64 && args.size_px <= 8192,
        "--size-px must be in 64..=8192"
    );
    anyhow::ensure!(args.half_extent_m > 0.0, "--half-extent-m must be > 0");
    let read = |p: &Option<PathBuf>, what: &str| -> anyhow::Result<Option<DetectionFile>> {
        p.as_ref()
            .map(|p| {
                DetectionFile::read(p).with_context(|| format!("reading {what} {}", p.display()))
            })
            .transpose()
    };
    let gt = read(&args.gt, "--gt")?;
    let pred = read(&args.pred, "--pred")?;
    let mut bag = BagSource::open(
        &args.bag,
        &BagSourceOptions {
            topics: args.topics.clone(),
            site: args.site.clone(),
            fixed_frame: args.fixed_frame.clone(),
        },
    )?;
    let mut assembler = FrameAssembler::new(bag.placer.topics().to_vec(), 50_000_000);
    let mut found: Option<SyncFrame> = None;
    let mut k = 0_usize;
    let limit = if args.stamp.is_some() {
        None
    } else {
        Some(args.frame + 1)
    };
    let bag_error = for_each_frame(&mut bag, &mut assembler, limit, |f| {
        let hit = match args.stamp {
            Some(s) => f.stamp_ns == s,
            None => k == args.frame,
        };
        if hit && found.is_none() {
            found = Some(f);
        }
        k += 1;
        Ok(())
    })?;
    let Some(frame) = found else {
        let what = args.stamp.map_or(format!("frame {}", args.frame), |s| {
            format!("a frame stamped {s}")
        });
        let extra = bag_error
            .map(|e| format!(" (the bag is damaged: {e})"))
            .unwrap_or_default();
        bail!(
            "bag {} has no {what}: it has {k} synchronized frames{extra}",
            args.bag.display()
        );
    };
    let token = DetectionFile::token(frame.stamp_ns);
    let boxes = |f: &Option<DetectionFile>, vehicles_only: bool| -> Vec<BevBox> {
        f.as_ref()
            .and_then(|f| f.results.get(&token))
            .map(|v| {
                v.iter()
                    .filter(|b| !vehicles_only || b.detection_name == VEHICLE)
                    .map(bev_box)
                    .collect()
            })
            .unwrap_or_default()
    };
    let (gt_boxes, pred_boxes) = (boxes(&gt, true), boxes(&pred, false));
    let (pts, idx) = frame_points(&frame);
    let colouring = if args.colour == "sensor" {
        PointColouring::Index
    } else {
        PointColouring::Height {
            min_z_m: -0.5,
            max_z_m: 4.0,
        }
    };
    let scene = BevScene {
        points: &pts,
        point_index: &idx,
        gt: &gt_boxes,
        pred: &pred_boxes,
        range_m: (args.range_m > 0.0).then_some(args.range_m),
        title: format!("{} FRAME {token}", bag.placer.fixed_frame()),
    };
    let view = BevView {
        half_extent_m: args.half_extent_m,
        size_px: args.size_px,
        ..BevView::default()
    };
    render_bev(&scene, &view, colouring)
        .write_png(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    tracing::info!(
        points = pts.len(),
        gt = gt_boxes.len(),
        pred = pred_boxes.len(),
        stamp = %token,
        "wrote {}",
        args.out.display()
    );
    Ok(())
}
