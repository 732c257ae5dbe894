//! Angle helpers for headings: wrapping to half-open ranges and aligning a heading known modulo pi.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

/// Wraps an angle modulo pi to `(-pi/2, pi/2]` (the convention of unresolved headings).
pub fn wrap_half_pi(a: f64) -> f64 {
    let w = (a + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    if w <= -FRAC_PI_2 { w + PI } else { w }
}

/// Flips a heading known modulo pi by pi when it is more than pi/2 away from `reference`, so that
/// the two differ by at most pi/2; the result is wrapped to `(-pi, pi]`.
pub fn align_yaw(yaw_rad: f64, reference_rad: f64) -> f64 {
    if wrap_pi(yaw_rad - reference_rad).abs() > FRAC_PI_2 {
        wrap_pi(yaw_rad + PI)
    } else {
        wrap_pi(yaw_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_angles_into_half_open_ranges() {
        assert!((wrap_pi(PI) - PI).abs() < 1e-15);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-15);
        assert!((wrap_pi(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_half_pi(-FRAC_PI_2) - FRAC_PI_2).abs() < 1e-15);
        assert!((wrap_half_pi(2.0) - (2.0 - PI)).abs() < 1e-12);
        assert!((wrap_half_pi(-0.3) + 0.3).abs() < 1e-15);
    }

    #[test]
    fn align_yaw_flips_only_beyond_a_right_angle() {
        assert!((align_yaw(-1.5, 1.5) - (PI - 1.5)).abs() < 1e-12);
        assert!((align_yaw(0.2, 1.5) - 0.2).abs() < 1e-12);
        // Across the +-pi seam: 3.1 and -3.1 are 0.08 apart, no flip.
        assert!((align_yaw(-3.1, 3.1) + 3.1).abs() < 1e-12);
    }
}
