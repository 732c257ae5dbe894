//! Theil-Sen lines: velocities and centres robust to a minority of outlying positions.

use crate::stats::median_midpoint;

/// The Theil-Sen line of `values` over `t_s`: the median of the pairwise slopes, and the median
/// of the values moved along that slope to `t0_s`. Robust to about 29 % outliers (a pose
/// re-solved at the wrong end of a partly seen object); `None` without two distinct times.
fn theil_sen(t_s: &[f64], values: &[f64], t0_s: f64) -> Option<(f64, f64)> {
    let mut slopes = Vec::with_capacity(t_s.len() * t_s.len().saturating_sub(1) / 2);
    for i in 0..t_s.len() {
        for j in i + 1..t_s.len() {
            let dt = t_s[j] - t_s[i];
            if dt.abs() > 1e-9 {
                slopes.push((values[j] - values[i]) / dt);
            }
        }
    }
    let slope = median_midpoint(&mut slopes)?;
    let mut at_t0: Vec<f64> = t_s
        .iter()
        .zip(values)
        .map(|(t, v)| v - slope * (t - t0_s))
        .collect();
    Some((slope, median_midpoint(&mut at_t0)?))
}

/// [`theil_sen`] of planar positions `xy` over `t_s`, per axis: the velocity and the position at
/// `t0_s`.
pub(super) fn theil_sen_xy(
    t_s: &[f64],
    xy: &[[f64; 2]],
    t0_s: f64,
) -> Option<([f64; 2], [f64; 2])> {
    let axis = |k: usize| {
        let values: Vec<f64> = xy.iter().map(|p| p[k]).collect();
        theil_sen(t_s, &values, t0_s)
    };
    let ((vx, x), (vy, y)) = (axis(0)?, axis(1)?);
    Some(([vx, vy], [x, y]))
}
