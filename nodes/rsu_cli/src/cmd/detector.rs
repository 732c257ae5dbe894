//! What `rsu train` and `rsu infer` share: a bag's synchronized site-frame frames, in order, and
//! the detector's grid options.

use std::path::Path;

use anyhow::Context as _;
use clap::Args as ClapArgs;
use rsu_detector::{GridSpec, ModelConfig};
use rsu_perception::discovery::SyncFrame;
use rsu_pipeline::discovery::FrameAssembler;
use rsu_pipeline::params::DiscoveryNodeParams;
use rsu_pipeline::{BagSource, BagSourceOptions, Flow};

/// Streams every synchronized frame of `bag` (all its PointCloud2 topics, placed by /tf_static)
/// into `each`, oldest first, after telling `opened` how many frames to expect. Returns the bag
/// error that ended reading early, if any (the frames before it were delivered).
pub fn for_each_frame(
    bag: &Path,
    opened: impl FnOnce(u64),
    mut each: impl FnMut(SyncFrame) -> anyhow::Result<()>,
) -> anyhow::Result<Option<String>> {
    let mut src = BagSource::open(bag, &BagSourceOptions::default())?;
    opened(src.expected_frames());
    let gap_ms = DiscoveryNodeParams::default().max_sync_gap_ms;
    let mut asm = FrameAssembler::new(src.placer.topics().to_vec(), (gap_ms * 1e6) as i64);
    let bag_error = src.for_each_input(|input| {
        for f in asm.push(input).context("synchronizing the sensors")? {
            each(f)?;
        }
        Ok(Flow::Continue)
    })?;
    for f in asm.finish() {
        each(f)?;
    }
    Ok(bag_error)
}

/// The grid and network of a new checkpoint.
#[derive(Debug, Clone, ClapArgs)]
pub struct NetArgs {
    /// Half the side of the square BEV grid around the site origin, metres.
    #[arg(long, default_value_t = GridSpec::default().range_m)]
    pub range_m: f32,
    /// Grid cell side, metres (2 * range / cell must be a multiple of 8).
    #[arg(long, default_value_t = GridSpec::default().cell_m)]
    pub cell_m: f32,
    /// The past frame stacked on each frame (frames earlier; 0: none), so motion is visible.
    #[arg(long, default_value_t = GridSpec::default().past_frames)]
    pub past_frames: usize,
    /// Channels of the first stage of the network.
    #[arg(long, default_value_t = ModelConfig::default().width)]
    pub width: usize,
    /// Output stride of the network (1 or 2 cells).
    #[arg(long, default_value_t = ModelConfig::default().out_stride)]
    pub out_stride: usize,
}

impl Default for NetArgs {
    /// The defaults of the command line.
    fn default() -> Self {
        let (grid, model) = (GridSpec::default(), ModelConfig::default());
        Self {
            range_m: grid.range_m,
            cell_m: grid.cell_m,
            past_frames: grid.past_frames,
            width: model.width,
            out_stride: model.out_stride,
        }
    }
}

impl NetArgs {
    /// The validated grid and network.
    pub fn resolve(&self) -> anyhow::Result<(GridSpec, ModelConfig)> {
        let grid = GridSpec {
            range_m: self.range_m,
            cell_m: self.cell_m,
            past_frames: self.past_frames,
        };
        grid.validate()
            .map_err(|e| anyhow::anyhow!("--range-m/--cell-m/--past-frames: {e}"))?;
        let model = ModelConfig {
            width: self.width,
            out_stride: self.out_stride,
        };
        model
            .validate()
            .map_err(|e| anyhow::anyhow!("--width/--out-stride: {e}"))?;
        Ok((grid, model))
    }
}
