//! Rigid BEV poses.

use super::angle::wrap_pi;

/// A rigid BEV transform `b_from_a`: a rotation by `yaw_rad` about +z, then a translation
/// `(x_m, y_m)`; `p_b = b_from_a.apply(p_a)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// Translation along x, metres.
    pub x_m: f64,
    /// Translation along y, metres.
    pub y_m: f64,
    /// Rotation about +z, radians.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// The identity.
    pub const IDENTITY: Self = Self {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };

    /// A pose from its parts.
    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// Maps a BEV point: `R(yaw) p + t`.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        self.mapper()(p)
    }

    /// [`Self::apply`] with the rotation's sine and cosine computed once, for mapping many
    /// points (the same arithmetic, so the same results bit for bit).
    pub fn mapper(&self) -> impl Fn([f64; 2]) -> [f64; 2] + Copy + use<> {
        let (s, c) = self.yaw_rad.sin_cos();
        let (x_m, y_m) = (self.x_m, self.y_m);
        move |p: [f64; 2]| [c * p[0] - s * p[1] + x_m, s * p[0] + c * p[1] + y_m]
    }

    /// `c_from_a = self (c_from_b) * other (b_from_a)`; the yaw is wrapped to `(-pi, pi]`.
    pub fn compose(&self, other: &Self) -> Self {
        let [x_m, y_m] = self.apply([other.x_m, other.y_m]);
        Self {
            x_m,
            y_m,
            yaw_rad: wrap_pi(self.yaw_rad + other.yaw_rad),
        }
    }

    /// `a_from_b` of `self = b_from_a`.
    pub fn inverse(&self) -> Self {
        let (s, c) = self.yaw_rad.sin_cos();
        Self {
            x_m: -(c * self.x_m + s * self.y_m),
            y_m: -(-s * self.x_m + c * self.y_m),
            yaw_rad: wrap_pi(-self.yaw_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_with_inverse_is_identity() {
        let a = Pose2::new(3.0, -2.0, 2.5);
        let id = a.compose(&a.inverse());
        assert!(id.x_m.abs() < 1e-12 && id.y_m.abs() < 1e-12 && id.yaw_rad.abs() < 1e-12);
        let p = [1.5, 0.25];
        let q = a.inverse().apply(a.apply(p));
        assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
    }

    #[test]
    fn compose_applies_right_operand_first() {
        let b_from_a = Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        let c_from_b = Pose2::new(0.0, 2.0, 0.0);
        let p = [1.0, 0.0];
        let direct = c_from_b.apply(b_from_a.apply(p));
        let composed = c_from_b.compose(&b_from_a).apply(p);
        assert!((direct[0] - composed[0]).abs() < 1e-12);
        assert!((direct[1] - composed[1]).abs() < 1e-12);
    }
}
