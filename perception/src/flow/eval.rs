//! End-point error (EPE) of a scene flow against the simulator's per-point truth.
//!
//! The truth of a source point is its true velocity times the frame gap, `v * dt`. That is the
//! first-order truth: a turning object moves its points along an arc, so for a yaw rate `w` the
//! true displacement differs from `v * dt` by about `|v| w dt^2 / 2` (1.4 cm for 14 m/s turning at
//! 0.2 rad/s over 0.1 s). Points are dynamic when their true speed exceeds a threshold (0.5 m/s by
//! default, [`DYNAMIC_SPEED_MPS`]), static otherwise.

/// Default speed above which a point counts as dynamic, m/s.
pub const DYNAMIC_SPEED_MPS: f32 = 0.5;

/// Default EPE under which a dynamic point counts as accurate ("strict accuracy"), metres.
pub const ACCURATE_EPE_M: f64 = 0.1;

/// Errors of [`EpeAccumulator::add_frame`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// The flow and the truth have different lengths.
    #[error("{flow} flow vectors for {truth} ground-truth velocities")]
    LengthMismatch {
        /// Number of flow vectors.
        flow: usize,
        /// Number of ground-truth velocities.
        truth: usize,
    },
    /// The time gap is not a finite positive number.
    #[error("time gap must be finite and > 0 s, got {0}")]
    InvalidTimeGap(f64),
}

/// EPE summary over every frame added.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpeStats {
    /// Points with true speed above the dynamic threshold.
    pub dynamic_points: usize,
    /// The other points.
    pub static_points: usize,
    /// Mean EPE over dynamic points, metres (NaN when there are none).
    pub mean_epe_dynamic_m: f64,
    /// Mean EPE over static points, metres (NaN when there are none).
    pub mean_epe_static_m: f64,
    /// Share (0..1) of dynamic points with EPE below the accuracy threshold.
    pub dynamic_accurate_share: f64,
    /// Share (0..1) of static points with EPE below the accuracy threshold.
    pub static_accurate_share: f64,
}

/// Accumulates EPE over frames.
#[derive(Debug, Clone, PartialEq)]
pub struct EpeAccumulator {
    dynamic_speed_mps: f32,
    accurate_epe_m: f64,
    dynamic_n: usize,
    dynamic_sum_m: f64,
    dynamic_accurate: usize,
    static_n: usize,
    static_sum_m: f64,
    static_accurate: usize,
}

impl Default for EpeAccumulator {
    fn default() -> Self {
        Self::new(DYNAMIC_SPEED_MPS, ACCURATE_EPE_M)
    }
}

impl EpeAccumulator {
    /// An empty accumulator with the given dynamic-speed and accuracy thresholds.
    pub fn new(dynamic_speed_mps: f32, accurate_epe_m: f64) -> Self {
        Self {
            dynamic_speed_mps,
            accurate_epe_m,
            dynamic_n: 0,
            dynamic_sum_m: 0.0,
            dynamic_accurate: 0,
            static_n: 0,
            static_sum_m: 0.0,
            static_accurate: 0,
        }
    }

    /// Adds one frame pair: the estimated flow of every source point and the true velocity of the
    /// same points, `dt_s` apart.
    pub fn add_frame(
        &mut self,
        flow_m: &[[f32; 3]],
        velocity_mps: &[[f32; 3]],
        dt_s: f64,
    ) -> Result<(), EvalError> {
        if flow_m.len() != velocity_mps.len() {
            return Err(EvalError::LengthMismatch {
                flow: flow_m.len(),
                truth: velocity_mps.len(),
            });
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(EvalError::InvalidTimeGap(dt_s));
        }
        let speed_sq = f64::from(self.dynamic_speed_mps).powi(2);
        for (f, v) in flow_m.iter().zip(velocity_mps) {
            let v = v.map(f64::from);
            let epe = (0..3)
                .map(|k| (f64::from(f[k]) - v[k] * dt_s).powi(2))
                .sum::<f64>()
                .sqrt();
            let accurate = usize::from(epe < self.accurate_epe_m);
            if v.iter().map(|x| x * x).sum::<f64>() > speed_sq {
                self.dynamic_n += 1;
                self.dynamic_sum_m += epe;
                self.dynamic_accurate += accurate;
            } else {
                self.static_n += 1;
                self.static_sum_m += epe;
                self.static_accurate += accurate;
            }
        }
        Ok(())
    }

    /// The summary so far.
    pub fn stats(&self) -> EpeStats {
        let ratio = |a: f64, n: usize| if n == 0 { f64::NAN } else { a / n as f64 };
        EpeStats {
            dynamic_points: self.dynamic_n,
            static_points: self.static_n,
            mean_epe_dynamic_m: ratio(self.dynamic_sum_m, self.dynamic_n),
            mean_epe_static_m: ratio(self.static_sum_m, self.static_n),
            dynamic_accurate_share: ratio(self.dynamic_accurate as f64, self.dynamic_n),
            static_accurate_share: ratio(self.static_accurate as f64, self.static_n),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_flow_has_zero_error_and_full_accuracy() {
        let v = [[10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.0]];
        let flow = [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, 0.0, 0.0]];
        let mut acc = EpeAccumulator::default();
        acc.add_frame(&flow, &v, 0.1).unwrap();
        let s = acc.stats();
        assert_eq!((s.dynamic_points, s.static_points), (1, 2));
        assert!(s.mean_epe_dynamic_m < 1e-6 && s.mean_epe_static_m < 1e-6);
        assert_eq!(s.dynamic_accurate_share, 1.0);
    }

    #[test]
    fn zero_flow_on_a_mover_costs_its_displacement() {
        let v = [[3.0, 4.0, 0.0]; 4];
        let mut acc = EpeAccumulator::default();
        acc.add_frame(&[[0.0; 3]; 4], &v, 0.1).unwrap();
        let s = acc.stats();
        assert!((s.mean_epe_dynamic_m - 0.5).abs() < 1e-6);
        assert_eq!(s.dynamic_accurate_share, 0.0);
        assert!(s.mean_epe_static_m.is_nan());
    }

    #[test]
    fn rejects_mismatched_lengths_and_bad_time_gaps() {
        let mut acc = EpeAccumulator::default();
        assert!(matches!(
            acc.add_frame(&[[0.0; 3]; 2], &[[0.0; 3]; 3], 0.1),
            Err(EvalError::LengthMismatch { flow: 2, truth: 3 })
        ));
        assert_eq!(
            acc.add_frame(&[], &[], 0.0),
            Err(EvalError::InvalidTimeGap(0.0))
        );
    }
}
