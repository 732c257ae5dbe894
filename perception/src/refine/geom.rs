//! Deterministic voxel downsampling for refinement, and the BEV pose [`Pose2`] (defined in
//! [`crate::geom::pose`], re-exported here for the old path).

pub use crate::geom::pose::Pose2;

/// One point per occupied voxel of side `cell_m` (the centroid of its points), in voxel order;
/// the input unchanged when `cell_m <= 0`. Within a voxel the points are summed in coordinate
/// order (`total_cmp`), so the output depends only on the set of points, not on their order.
pub fn voxel_downsample(points: &[[f32; 3]], cell_m: f64) -> Vec<[f32; 3]> {
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return points.to_vec();
    }
    let inv = 1.0 / cell_m;
    let keys: Vec<[i64; 3]> = points
        .iter()
        .map(|p| p.map(|v| floor_to_i64(f64::from(v) * inv)))
        .collect();
    let mut out = Vec::new();
    if let Some(mut packed) = packed_keys(&keys) {
        // Fast path: one integer per point, `voxel key | point index`, in voxel order (all
        // distinct, so any sort gives the same order).
        packed.sort_unstable();
        let index_bits = index_bits(points.len());
        let index_mask = (1_u64 << index_bits) - 1;
        let mut run: Vec<[f32; 3]> = Vec::new();
        let mut i = 0;
        while i < packed.len() {
            let key = packed[i] >> index_bits;
            run.clear();
            while let Some(&k) = packed.get(i)
                && k >> index_bits == key
            {
                run.push(points[(k & index_mask) as usize]);
                i += 1;
            }
            if run.len() > 1 {
                run.sort_unstable_by(point_cmp);
            }
            out.push(centroid(&run));
        }
    } else {
        let mut keyed: Vec<([i64; 3], [f32; 3])> =
            keys.into_iter().zip(points.iter().copied()).collect();
        keyed.sort_unstable_by(|a, b| a.0.cmp(&b.0).then_with(|| point_cmp(&a.1, &b.1)));
        for run in keyed.chunk_by(|a, b| a.0 == b.0) {
            let pts: Vec<[f32; 3]> = run.iter().map(|(_, p)| *p).collect();
            out.push(centroid(&pts));
        }
    }
    out
}

/// `t.floor() as i64` (saturating, NaN to 0) without the software `floor` of the baseline x86-64
/// target: truncation, minus one for negative non-integers.
fn floor_to_i64(t: f64) -> i64 {
    let i = t as i64;
    if (i as f64) > t {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// Bits of a point index of `n` points.
fn index_bits(n: usize) -> u32 {
    usize::BITS - n.saturating_sub(1).leading_zeros()
}

/// Each point's voxel key, offset to the smallest and packed with as many bits per axis as its
/// span needs, then shifted up past the point's index: integers in the order of `(key, index)`.
/// `None` when that does not fit in 64 bits.
fn packed_keys(keys: &[[i64; 3]]) -> Option<Vec<u64>> {
    let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
    for k in keys {
        for a in 0..3 {
            lo[a] = lo[a].min(k[a]);
            hi[a] = hi[a].max(k[a]);
        }
    }
    let mut bits = [0_u32; 3];
    for a in 0..3 {
        let span = hi[a].checked_sub(lo[a])?;
        bits[a] = u64::BITS - (span.max(0) as u64).leading_zeros();
    }
    let index_bits = index_bits(keys.len());
    if bits.iter().sum::<u32>() + index_bits > u64::BITS {
        return None;
    }
    let packed = keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let d = |a: usize| (k[a] - lo[a]) as u64;
            let key = (((d(0) << bits[1]) | d(1)) << bits[2]) | d(2);
            (key << index_bits) | i as u64
        })
        .collect();
    Some(packed)
}

/// Coordinate order of two points (`total_cmp`, x then y then z).
fn point_cmp(a: &[f32; 3], b: &[f32; 3]) -> std::cmp::Ordering {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.total_cmp(y))
        .find(|o| o.is_ne())
        .unwrap_or(std::cmp::Ordering::Equal)
}

/// The centroid of `points` (summed in their order, in f64).
fn centroid(points: &[[f32; 3]]) -> [f32; 3] {
    let mut sum = [0.0_f64; 3];
    for p in points {
        for (s, v) in sum.iter_mut().zip(p) {
            *s += f64::from(*v);
        }
    }
    let n = points.len() as f64;
    sum.map(|s| (s / n) as f32)
}

/// Downsamples `points` to at most `max_points`: voxels of side `cell_m`; when that leaves too
/// many, once more with the side scaled by the square root of the excess (points of a vehicle lie
/// on surfaces), then every k-th point if still needed. Deterministic.
pub fn cap_points(points: &[[f32; 3]], cell_m: f64, max_points: usize) -> Vec<[f32; 3]> {
    let mut out = voxel_downsample(points, cell_m);
    if out.len() > max_points && cell_m > 0.0 && max_points > 0 {
        let scale = (out.len() as f64 / max_points as f64).sqrt() * 1.1;
        out = voxel_downsample(&out, cell_m * scale);
    }
    stride_subsample(&out, max_points)
}

/// Every k-th point so that at most `max_points` remain (`max_points == 0`: no cap).
pub fn stride_subsample<T: Copy>(points: &[T], max_points: usize) -> Vec<T> {
    if max_points == 0 || points.len() <= max_points {
        return points.to_vec();
    }
    let stride = points.len().div_ceil(max_points);
    points.iter().step_by(stride).copied().collect()
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// The straightforward voxel downsampling: `(voxel, point)` pairs sorted lexicographically,
    /// each run's points summed in that order.
    fn reference_voxel_downsample(points: &[[f32; 3]], cell_m: f64) -> Vec<[f32; 3]> {
        let inv = 1.0 / cell_m;
        let mut keyed: Vec<([i64; 3], [f32; 3])> = points
            .iter()
            .map(|p| (p.map(|v| (f64::from(v) * inv).floor() as i64), *p))
            .collect();
        keyed.sort_by(|a, b| a.0.cmp(&b.0).then(point_cmp(&a.1, &b.1)));
        keyed
            .chunk_by(|a, b| a.0 == b.0)
            .map(|run| {
                let mut sum = [0.0_f64; 3];
                for (_, p) in run {
                    for k in 0..3 {
                        sum[k] += f64::from(p[k]);
                    }
                }
                sum.map(|s| (s / run.len() as f64) as f32)
            })
            .collect()
    }

    /// Bit patterns, so that -0.0 and NaN compare exactly.
    fn bits(points: &[[f32; 3]]) -> Vec<[u32; 3]> {
        points.iter().map(|p| p.map(f32::to_bits)).collect()
    }

    #[test]
    fn floor_to_i64_is_floor_then_saturating_cast() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            2.0_f64.powi(52) + 0.5,
            -(2.0_f64.powi(52)) - 0.5,
            2.0_f64.powi(63),
            -(2.0_f64.powi(63)),
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        values.extend((0..10_000).map(|_| rng.gen_range(-1e4..1e4)));
        for t in values {
            assert_eq!(floor_to_i64(t), t.floor() as i64, "{t}");
        }
    }

    #[test]
    fn voxel_downsample_matches_the_reference_in_every_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // A vehicle-sized cloud with repeated points, -0.0 and points on voxel boundaries.
        let mut pts: Vec<[f32; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.gen_range(-2.5_f32..2.5),
                    rng.gen_range(-1.0_f32..1.0),
                    rng.gen_range(0.0_f32..1.6),
                ]
            })
            .collect();
        pts.extend_from_within(0..200);
        pts.extend([[-0.0, 0.0, 0.0], [0.0, -0.0, 0.05], [0.1, 0.15, -0.05]]);
        for cell_m in [0.01, 0.05, 0.13, 1.0] {
            let fast = voxel_downsample(&pts, cell_m);
            assert_eq!(bits(&fast), bits(&reference_voxel_downsample(&pts, cell_m)));
            // The order of the input does not matter.
            let mut shuffled = pts.clone();
            shuffled.reverse();
            shuffled.rotate_left(777);
            assert_eq!(bits(&voxel_downsample(&shuffled, cell_m)), bits(&fast));
        }
        // Keys too wide to pack in 64 bits (and a non-finite point): the general path.
        let mut wide = pts.clone();
        wide.push([3.0e38, -3.0e38, 1.0]);
        wide.push([f32::NAN, 0.5, 0.5]);
        assert_eq!(
            bits(&voxel_downsample(&wide, 0.05)),
            bits(&reference_voxel_downsample(&wide, 0.05))
        );
        assert!(voxel_downsample(&[], 0.05).is_empty());
    }

    #[test]
    fn cap_points_bounds_the_count_and_is_deterministic() {
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|i| {
                let t = i as f32 * 0.001;
                [t * 4.0, (t * 7.0).sin(), (t * 3.0).cos()]
            })
            .collect();
        let a = cap_points(&pts, 0.01, 300);
        let b = cap_points(&pts, 0.01, 300);
        assert!(a.len() <= 300 && a.len() > 50, "{}", a.len());
        assert_eq!(a, b);
    }
}
