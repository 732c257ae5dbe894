//! Order statistics (quantiles and medians) for the whole crate, one function per rule.
//!
//! The stages use different rules on purpose, and each rule is part of the numbers they produce,
//! so the names say the rule: nearest rank (rounded or floored), the midpoint median, the upper
//! median, and numpy's linear interpolation. Every sort is by `total_cmp`, so a NaN is ordered
//! (after `+inf`, a negative NaN before `-inf`) instead of poisoning the comparison; where a rule
//! drops NaNs, its name says so.

/// The `q`-quantile of `values` by nearest rank: the element at `round((n - 1) * q)` of the sorted
/// values, `q` clamped to `0..=1`; `None` when empty. Sorts `values` in place (callers that need
/// the sorted values afterwards rely on it).
pub fn quantile_nearest_rank(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    let k = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    values.get(k).copied()
}

/// [`quantile_nearest_rank`] of already sorted `f32` values, the rank computed in `f32`
/// (`round((n - 1) * q)`, `q` in `0..=1`, not clamped), as the ground model's cell statistics do.
/// `None` when empty.
pub fn quantile_nearest_rank_sorted_f32(sorted: &[f32], q: f32) -> Option<f32> {
    let last = sorted.len().checked_sub(1)?;
    sorted.get((last as f32 * q).round() as usize).copied()
}

/// The lower quartile by floored rank: the element at `(n - 1) / 4` (integer division) in
/// `total_cmp` order; `None` when empty. Reorders `values` (a selection, not a full sort: O(n)).
pub fn lower_quartile_floor_rank_f32(values: &mut [f32]) -> Option<f32> {
    let k = values.len().checked_sub(1)? / 4;
    let (_, &mut v, _) = values.select_nth_unstable_by(k, f32::total_cmp);
    Some(v)
}

/// The median with the midpoint rule: the middle value, or the mean of the middle two for an even
/// count; `None` when empty. Sorts `values` in place.
pub fn median_midpoint(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// The upper median of already sorted values: the element at `n / 2` (no averaging, so the result
/// is one of the values); `None` when empty.
pub fn upper_median_sorted(sorted: &[f64]) -> Option<f64> {
    sorted.get(sorted.len() / 2).copied()
}

/// The `q`-quantile (`q` in `0..=1`) of the non-NaN `values` with linear interpolation between
/// the two nearest ranks (numpy's default rule), in `f64`; `None` when no value is a number.
pub fn quantile_linear_ignoring_nan(values: &[f32], q: f64) -> Option<f64> {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let rank = q * (v.len() - 1) as f64;
    let lo = rank.floor() as usize;
    let hi = rank.ceil() as usize;
    let frac = rank - lo as f64;
    Some(f64::from(v[lo]) + (f64::from(v[hi]) - f64::from(v[lo])) * frac)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_rounds_the_rank_and_clamps_q() {
        let mut v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile_nearest_rank(&mut v, 0.5), Some(3.0));
        assert_eq!(v, [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(quantile_nearest_rank(&mut v, -1.0), Some(1.0));
        assert_eq!(quantile_nearest_rank(&mut v, 2.0), Some(4.0));
        assert_eq!(quantile_nearest_rank(&mut [], 0.5), None);
    }

    #[test]
    fn nearest_rank_sorts_nan_last() {
        let mut v = [f64::NAN, 1.0, 2.0];
        assert_eq!(quantile_nearest_rank(&mut v, 0.5), Some(2.0));
        assert!(quantile_nearest_rank(&mut v, 1.0).is_some_and(f64::is_nan));
    }

    #[test]
    fn f32_nearest_rank_rounds_in_f32() {
        // 5 * 0.9_f32 is 4.4999998 exactly, which f32 rounds to 4.5 and then up to rank 5.
        let v = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile_nearest_rank_sorted_f32(&v, 0.9), Some(5.0));
        assert_eq!(quantile_nearest_rank_sorted_f32(&[], 0.9), None);
    }

    #[test]
    fn lower_quartile_takes_the_floored_rank() {
        let mut v = [9.0, 1.0, 5.0, 3.0, 7.0, 2.0];
        // (6 - 1) / 4 = 1: the second smallest.
        assert_eq!(lower_quartile_floor_rank_f32(&mut v), Some(2.0));
        assert_eq!(lower_quartile_floor_rank_f32(&mut []), None);
    }

    #[test]
    fn medians_differ_on_even_counts() {
        let mut v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(median_midpoint(&mut v), Some(2.5));
        assert_eq!(upper_median_sorted(&v), Some(3.0));
        assert_eq!(median_midpoint(&mut []), None);
        assert_eq!(upper_median_sorted(&[]), None);
    }

    #[test]
    fn linear_quantile_interpolates_and_ignores_nan() {
        let v = [f32::NAN, 0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_linear_ignoring_nan(&v, 0.25), Some(1.0));
        let q = quantile_linear_ignoring_nan(&v, 0.3).unwrap_or(f64::NAN);
        assert!((q - 1.2).abs() < 1e-12, "{q}");
        assert_eq!(quantile_linear_ignoring_nan(&[f32::NAN], 0.5), None);
    }
}
