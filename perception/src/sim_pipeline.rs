//! The whole labelling pipeline run in-process on a simulated recording (no bag), for tests,
//! examples and benchmarks.
//!
//! The one module that uses both the simulator ([`crate::sim`]) and the labelling stages
//! ([`crate::refine`]), so that neither of those depends on the other.

use crate::labels::{DetectionBox, DetectionFile};
use crate::refine::{PipelineParams, RefineError, SequenceResult, labels_file, run_sequence};
use crate::sim::{Simulator, site_sync_frame};

/// The first `frames` frames of a simulated recording run in-process through [`run_sequence`]
/// (no bag), with the ground truth of the same frames as a labels file. The pipeline's
/// `num_sensors` is the simulated site's, whatever `params` says.
pub fn run_simulated(
    sim: &mut Simulator,
    frames: usize,
    params: &PipelineParams,
    clock_s: &mut dyn FnMut() -> f64,
) -> Result<(DetectionFile, SequenceResult), RefineError> {
    let site = sim.site();
    let params = PipelineParams {
        num_sensors: site.sensors.len() as u32,
        ..params.clone()
    };
    let mut gt_boxes: Vec<DetectionBox> = Vec::new();
    let mut stamps = Vec::new();
    let sequence = (0..frames).map(|_| {
        let f = sim.next_frame();
        gt_boxes.extend(f.gt_boxes());
        stamps.push(f.stamp_ns);
        site_sync_frame(&f, &site)
    });
    let result = run_sequence(sequence, &params, clock_s)?;
    Ok((labels_file(&stamps, gt_boxes), result))
}
