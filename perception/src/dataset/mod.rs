//! Readers of public datasets' own layouts (for `rsu import`): frames, sensor poses and ground
//! truth in the site frame. Writing bags is the CLI's part; this module never sees ROS types.

pub mod tumtraf;
pub mod v2x_sim;

use std::collections::BTreeMap;

use nalgebra::Point3;

use crate::labels::{DetectionBox, DetectionFile};

/// A GT box before the velocity is known.
#[derive(Debug, Clone)]
pub(crate) struct Pending {
    pub(crate) token_stamp: i64,
    pub(crate) uid: String,
    pub(crate) centre: Point3<f64>,
    pub(crate) b: DetectionBox,
}

/// Central (or one-sided) differences of each uuid's centres, neighbours within 0.3 s.
pub(crate) fn fill_velocities(pending: &mut [Pending]) {
    const MAX_DT_NS: i64 = 300_000_000;
    let mut by_uid: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, p) in pending.iter().enumerate() {
        by_uid.entry(p.uid.as_str()).or_default().push(i);
    }
    let mut velocities = vec![[0.0; 2]; pending.len()];
    for idx in by_uid.values() {
        for (k, &i) in idx.iter().enumerate() {
            let t = pending[i].token_stamp;
            let prev = k
                .checked_sub(1)
                .map(|k| idx[k])
                .filter(|&j| t - pending[j].token_stamp <= MAX_DT_NS);
            let next = idx
                .get(k + 1)
                .copied()
                .filter(|&j| pending[j].token_stamp - t <= MAX_DT_NS);
            let (a, b) = match (prev, next) {
                (Some(a), Some(b)) => (a, b),
                (Some(a), None) => (a, i),
                (None, Some(b)) => (i, b),
                (None, None) => continue,
            };
            let dt = (pending[b].token_stamp - pending[a].token_stamp) as f64 * 1e-9;
            if dt > 0.0 {
                let d = pending[b].centre - pending[a].centre;
                velocities[i] = [d.x / dt, d.y / dt];
            }
        }
    }
    for (p, v) in pending.iter_mut().zip(velocities) {
        p.b.velocity = v;
    }
}

/// The ground-truth file of an import: every labeled frame (also those without boxes) keyed by
/// its token, velocities filled in.
pub(crate) fn gt_file(
    generator: &str,
    labeled_tokens: &[i64],
    mut pending: Vec<Pending>,
) -> DetectionFile {
    fill_velocities(&mut pending);
    let mut gt = DetectionFile::default();
    for (k, v) in [
        ("use_lidar", true),
        ("use_camera", false),
        ("use_radar", false),
        ("use_map", false),
        ("use_external", false),
    ] {
        gt.meta.insert(k.into(), v.into());
    }
    gt.meta.insert("generator".into(), generator.into());
    gt.meta.insert(
        "velocity".into(),
        "finite difference of one object's centres over the neighbouring frames (<= 0.3 s); 0 when seen once".into(),
    );
    for t in labeled_tokens {
        gt.results.entry(DetectionFile::token(*t)).or_default();
    }
    for p in pending {
        gt.results
            .entry(p.b.sample_token.clone())
            .or_default()
            .push(p.b);
    }
    gt
}
