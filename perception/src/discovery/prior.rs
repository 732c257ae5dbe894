//! Objects from boxes another detector found (the BEV detector of self-training): each box
//! takes the frame's non-ground points inside it, so the tracker and offline refinement work on
//! them exactly as on clustered objects.

use crate::boxfit::FittedBox;
use crate::geom::angle::wrap_half_pi;

use super::{DiscoveredObject, PointSource, SyncFrame};

/// A box found by a detector, in the site frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxPrior {
    /// Centre `[x, y, z]`, metres (z at mid-height).
    pub centre: [f64; 3],
    /// Extent along `yaw`, metres.
    pub length_m: f64,
    /// Extent across `yaw`, metres.
    pub width_m: f64,
    /// Vertical extent, metres.
    pub height_m: f64,
    /// Heading, radians (any range; the object's box keeps it modulo pi, as discovery's do).
    pub yaw: f64,
    /// The detector's confidence in 0..1 (the object's score, fused with the points' evidence
    /// when [`PriorParams::fuse_score`]).
    pub score: f64,
}

/// Something that finds boxes in synchronized frames (the BEV detector): the objects of a
/// detector-sourced pipeline are its boxes with their points ([`super::Discoverer::objects_in_boxes`]).
pub trait BoxSource: Send + std::fmt::Debug {
    /// The boxes of one frame, site frame. Called on every frame in stamp order (a source may
    /// keep state from one frame to the next, as the detector's two-frame features do).
    fn boxes(&mut self, frame: &SyncFrame) -> Vec<BoxPrior>;
}

/// How box priors gather their points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorParams {
    /// A point belongs to a box when it is within this of the box's footprint and of its
    /// vertical extent, metres (detector boxes are a few tens of centimetres off).
    pub margin_m: f64,
    /// Boxes with fewer points are dropped (nothing for refinement to align).
    pub min_points: u32,
    /// Replace the detector's box by discovery's L-shape fit of its points where that fit
    /// passes the dimension filter ([`super::Discoverer::objects_in_boxes`]).
    pub refit: bool,
    /// Score each object by the geometric mean of the detector's score and discovery's score
    /// of its points ([`super::Discoverer::objects_in_boxes`]).
    pub fuse_score: bool,
}

impl Default for PriorParams {
    fn default() -> Self {
        Self {
            margin_m: 0.3,
            min_points: 5,
            refit: true,
            fuse_score: true,
        }
    }
}

/// The discovered objects of `boxes` over one frame's non-ground points (`xyz` with their
/// sensor index and capture time). A point inside several boxes goes to the highest-scored one.
/// Objects come out by descending score, ties by position, as discovery's do.
pub(super) fn objects_of_boxes(
    boxes: &[BoxPrior],
    params: &PriorParams,
    xyz: &[[f32; 3]],
    sensor: &[u8],
    time_s: &[f32],
) -> Vec<DiscoveredObject> {
    let mut order: Vec<usize> = (0..boxes.len()).filter(|&i| valid(&boxes[i])).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (&boxes[a], &boxes[b]);
        b.score
            .total_cmp(&a.score)
            .then(a.centre[0].total_cmp(&b.centre[0]))
            .then(a.centre[1].total_cmp(&b.centre[1]))
    });
    let frames: Vec<Footprint> = order
        .iter()
        .map(|&i| Footprint::new(&boxes[i], params.margin_m))
        .collect();
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); order.len()];
    for (k, p) in xyz.iter().enumerate() {
        if let Some(j) = frames.iter().position(|f| f.contains(p)) {
            members[j].push(k);
        }
    }
    order
        .iter()
        .zip(members)
        .filter(|(_, idx)| idx.len() >= params.min_points as usize)
        .map(|(&i, idx)| object(&boxes[i], &idx, xyz, sensor, time_s))
        .collect()
}

fn valid(b: &BoxPrior) -> bool {
    b.centre.iter().all(|v| v.is_finite())
        && [b.length_m, b.width_m, b.height_m]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
        && b.yaw.is_finite()
        && b.score.is_finite()
}

/// A box grown by the margin, in its own axes.
struct Footprint {
    centre: [f64; 3],
    cos: f64,
    sin: f64,
    half: [f64; 3],
    /// Bounding radius squared, a cheap first test.
    r2: f64,
}

impl Footprint {
    fn new(b: &BoxPrior, margin_m: f64) -> Self {
        let half = [
            b.length_m / 2.0 + margin_m,
            b.width_m / 2.0 + margin_m,
            b.height_m / 2.0 + margin_m,
        ];
        Self {
            centre: b.centre,
            cos: b.yaw.cos(),
            sin: b.yaw.sin(),
            half,
            r2: half[0] * half[0] + half[1] * half[1],
        }
    }

    fn contains(&self, p: &[f32; 3]) -> bool {
        let dx = f64::from(p[0]) - self.centre[0];
        let dy = f64::from(p[1]) - self.centre[1];
        if dx * dx + dy * dy > self.r2 || (f64::from(p[2]) - self.centre[2]).abs() > self.half[2] {
            return false;
        }
        (dx * self.cos + dy * self.sin).abs() <= self.half[0]
            && (-dx * self.sin + dy * self.cos).abs() <= self.half[1]
    }
}

fn object(
    b: &BoxPrior,
    idx: &[usize],
    xyz: &[[f32; 3]],
    sensor: &[u8],
    time_s: &[f32],
) -> DiscoveredObject {
    // A fitted box has length >= width and its heading in (-pi/2, pi/2].
    let (length_m, width_m, yaw) = if b.width_m > b.length_m {
        (b.width_m, b.length_m, b.yaw + std::f64::consts::FRAC_PI_2)
    } else {
        (b.length_m, b.width_m, b.yaw)
    };
    let mut counts: Vec<u8> = idx.iter().map(|&k| sensor[k]).collect();
    counts.sort_unstable();
    let mut sources: Vec<PointSource> = Vec::new();
    for s in counts {
        match sources.last_mut() {
            Some(last) if last.1 == s => last.2 += 1,
            _ => sources.push((0, s, 1)),
        }
    }
    DiscoveredObject {
        fitted: FittedBox {
            centre: b.centre,
            length_m,
            width_m,
            height_m: b.height_m,
            yaw: wrap_half_pi(yaw),
            criterion_value: 0.0,
        },
        score: b.score.clamp(0.0, 1.0),
        num_points: idx.len() as u32,
        num_sensors: sources.len() as u32,
        num_frames: 1,
        sources,
        points: idx.iter().map(|&k| xyz[k]).collect(),
        point_time_s: idx.iter().map(|&k| time_s[k]).collect(),
    }
}
