//! Constant-velocity Kalman filter over `[x, y, z, yaw, l, w, h, vx, vy, vz]` with a variable time step.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

pub use crate::geom::angle::{align_yaw, wrap_half_pi, wrap_pi};

/// Filter state `[x, y, z, yaw, l, w, h, vx, vy, vz]` (metres, radians, metres per second).
pub(crate) type State = SVector<f64, 10>;
type Cov = SMatrix<f64, 10, 10>;
/// Measurement `[x, y, z, yaw, l, w, h]`.
pub(crate) type Measurement = SVector<f64, 7>;

/// Index of yaw in the state and the measurement.
pub(crate) const YAW: usize = 3;

/// Process noise of the constant-velocity model, per unit of elapsed time.
///
/// Position and velocity follow piecewise-constant white acceleration (per axis, over a step of
/// `dt`: `Q_pp = a^2 dt^4 / 4`, `Q_pv = a^2 dt^3 / 2`, `Q_vv = a^2 dt^2`); yaw and the three
/// extents follow a random walk whose step standard deviation is `rate * dt`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProcessNoise {
    /// Standard deviation of horizontal acceleration, m/s^2 (default 3: firm braking or turning at
    /// an intersection).
    pub accel_xy_mps2: f64,
    /// Standard deviation of vertical acceleration, m/s^2 (default 0.5: roads are nearly flat).
    pub accel_z_mps2: f64,
    /// Standard deviation of the yaw rate, rad/s (default 0.6: a car turning at an intersection).
    pub yaw_rate_radps: f64,
    /// Standard deviation of the rate of change of each extent, m/s (default 0.5: discovered boxes
    /// grow and shrink as the visible part of the vehicle changes).
    pub size_rate_mps: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        Self {
            accel_xy_mps2: 3.0,
            accel_z_mps2: 0.5,
            yaw_rate_radps: 0.6,
            size_rate_mps: 0.5,
        }
    }
}

/// Measurement noise: standard deviations of a detection's box parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeasurementStd {
    /// Centre x and y, metres (default 0.4: L-shape centres of partly seen vehicles wander).
    pub xy_m: f64,
    /// Centre z, metres (default 0.2).
    pub z_m: f64,
    /// Yaw (modulo pi), radians (default 0.15).
    pub yaw_rad: f64,
    /// Length, metres (default 0.6: the least observed extent).
    pub length_m: f64,
    /// Width, metres (default 0.3).
    pub width_m: f64,
    /// Height, metres (default 0.2).
    pub height_m: f64,
}

impl Default for MeasurementStd {
    fn default() -> Self {
        Self {
            xy_m: 0.4,
            z_m: 0.2,
            yaw_rad: 0.15,
            length_m: 0.6,
            width_m: 0.3,
            height_m: 0.2,
        }
    }
}

impl MeasurementStd {
    fn variances(&self) -> [f64; 7] {
        [
            self.xy_m,
            self.xy_m,
            self.z_m,
            self.yaw_rad,
            self.length_m,
            self.width_m,
            self.height_m,
        ]
        .map(|s| s * s)
    }
}

/// The filter: state mean and covariance.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Kalman {
    /// State mean.
    pub x: State,
    /// State covariance.
    pub p: Cov,
}

impl Kalman {
    /// A filter at the measurement, with zero velocity of standard deviation `init_velocity_std_mps`.
    pub fn new(z: &Measurement, meas: &MeasurementStd, init_velocity_std_mps: f64) -> Self {
        let mut x = State::zeros();
        x.fixed_rows_mut::<7>(0).copy_from(z);
        x[YAW] = wrap_pi(x[YAW]);
        let mut p = Cov::zeros();
        for (i, var) in meas.variances().into_iter().enumerate() {
            p[(i, i)] = var;
        }
        let vel_var = init_velocity_std_mps * init_velocity_std_mps;
        for i in 7..10 {
            p[(i, i)] = vel_var;
        }
        Self { x, p }
    }

    /// Advances the state by `dt_s` seconds.
    pub fn predict(&mut self, dt_s: f64, q: &ProcessNoise) {
        let mut f = Cov::identity();
        for axis in 0..3 {
            f[(axis, 7 + axis)] = dt_s;
        }
        self.x = f * self.x;
        self.x[YAW] = wrap_pi(self.x[YAW]);
        let mut qm = Cov::zeros();
        for (axis, accel) in [
            (0, q.accel_xy_mps2),
            (1, q.accel_xy_mps2),
            (2, q.accel_z_mps2),
        ] {
            let a2 = accel * accel;
            qm[(axis, axis)] = a2 * dt_s.powi(4) / 4.0;
            qm[(axis, 7 + axis)] = a2 * dt_s.powi(3) / 2.0;
            qm[(7 + axis, axis)] = a2 * dt_s.powi(3) / 2.0;
            qm[(7 + axis, 7 + axis)] = a2 * dt_s * dt_s;
        }
        qm[(YAW, YAW)] = (q.yaw_rate_radps * dt_s).powi(2);
        for i in 4..7 {
            qm[(i, i)] = (q.size_rate_mps * dt_s).powi(2);
        }
        self.p = f * self.p * f.transpose() + qm;
    }

    /// Corrects the state with a measurement whose yaw was already aligned with the state's.
    ///
    /// The yaw innovation is wrapped to `(-pi, pi]`; the covariance update is Joseph's form. When
    /// the innovation covariance cannot be factored (never with positive noise; guarded anyway),
    /// the filter restarts at the measurement and keeps its velocity.
    pub fn update(&mut self, z: &Measurement, meas: &MeasurementStd, init_velocity_std_mps: f64) {
        let r = SMatrix::<f64, 7, 7>::from_diagonal(&SVector::<f64, 7>::from(meas.variances()));
        let ph_t: SMatrix<f64, 10, 7> = self.p.fixed_columns::<7>(0).into_owned();
        let s: SMatrix<f64, 7, 7> = self.p.fixed_view::<7, 7>(0, 0).into_owned() + r;
        let Some(chol) = s.cholesky() else {
            let velocity = self.x.fixed_rows::<3>(7).into_owned();
            *self = Self::new(z, meas, init_velocity_std_mps);
            self.x.fixed_rows_mut::<3>(7).copy_from(&velocity);
            return;
        };
        // K = P H^T S^-1, computed as (S^-1 H P)^T since S and P are symmetric.
        let k: SMatrix<f64, 10, 7> = chol.solve(&ph_t.transpose()).transpose();
        let mut innovation = z - self.x.fixed_rows::<7>(0);
        innovation[YAW] = wrap_pi(innovation[YAW]);
        self.x += k * innovation;
        self.x[YAW] = wrap_pi(self.x[YAW]);
        let mut kh = Cov::zeros();
        kh.fixed_columns_mut::<7>(0).copy_from(&k);
        let i_kh = Cov::identity() - kh;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predict_moves_position_by_velocity_times_dt() {
        let z = Measurement::from([1.0, 2.0, 0.5, 0.0, 4.0, 2.0, 1.5]);
        let mut kf = Kalman::new(&z, &MeasurementStd::default(), 10.0);
        kf.x[7] = 3.0;
        kf.x[8] = -1.0;
        kf.predict(0.25, &ProcessNoise::default());
        assert!((kf.x[0] - 1.75).abs() < 1e-12);
        assert!((kf.x[1] - 1.75).abs() < 1e-12);
        // Covariance stays symmetric.
        assert!((kf.p - kf.p.transpose()).abs().max() < 1e-12);
    }
}
