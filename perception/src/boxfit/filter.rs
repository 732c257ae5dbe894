//! Vehicle dimension filter: keeps fitted boxes whose size and point count are plausible for a wheeled
//! vehicle, from small cars (about 3.0 x 1.4 x 1.2 m) to buses and trailers (about 18 x 2.6 x 4.2 m).

use super::FittedBox;
use crate::params::{ParamError, non_negative, ordered};

/// Size and point-count bounds for a vehicle box (all bounds inclusive).
///
/// The lower bounds sit a little below a small car's size because fitted boxes of partly seen vehicles
/// come out short; the upper bounds sit a little above an articulated bus or a trailer's.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DimensionFilter {
    /// Smallest length, metres.
    pub min_length_m: f64,
    /// Largest length, metres.
    pub max_length_m: f64,
    /// Smallest width, metres.
    pub min_width_m: f64,
    /// Largest width, metres.
    pub max_width_m: f64,
    /// Smallest height above the local ground, metres.
    pub min_height_m: f64,
    /// Largest height above the local ground, metres.
    pub max_height_m: f64,
    /// Fewest points in the cluster.
    pub min_points: usize,
    /// Most points in the cluster.
    pub max_points: usize,
}

impl Default for DimensionFilter {
    fn default() -> Self {
        Self {
            min_length_m: 2.5,
            max_length_m: 19.0,
            min_width_m: 1.2,
            max_width_m: 3.0,
            min_height_m: 1.0,
            max_height_m: 4.6,
            min_points: 10,
            max_points: 200_000,
        }
    }
}

impl DimensionFilter {
    /// Checks ranges (every bound finite and >= 0, each minimum at most its maximum); the error
    /// names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (key, v) in [
            ("min_length_m", self.min_length_m),
            ("max_length_m", self.max_length_m),
            ("min_width_m", self.min_width_m),
            ("max_width_m", self.max_width_m),
            ("min_height_m", self.min_height_m),
            ("max_height_m", self.max_height_m),
        ] {
            non_negative(key, v)?;
        }
        ordered(
            "min_length_m",
            self.min_length_m,
            "max_length_m",
            self.max_length_m,
        )?;
        ordered(
            "min_width_m",
            self.min_width_m,
            "max_width_m",
            self.max_width_m,
        )?;
        ordered(
            "min_height_m",
            self.min_height_m,
            "max_height_m",
            self.max_height_m,
        )?;
        ordered(
            "min_points",
            self.min_points as f64,
            "max_points",
            self.max_points as f64,
        )
    }
}

/// Why [`DimensionFilter::check`] rejected a box (the first bound violated, in field order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Rejection {
    /// Shorter than `min_length_m`.
    TooShort,
    /// Longer than `max_length_m`.
    TooLong,
    /// Narrower than `min_width_m`.
    TooNarrow,
    /// Wider than `max_width_m`.
    TooWide,
    /// Lower than `min_height_m`.
    TooLow,
    /// Higher than `max_height_m`.
    TooHigh,
    /// Fewer points than `min_points`.
    TooFewPoints,
    /// More points than `max_points`.
    TooManyPoints,
}

impl DimensionFilter {
    /// Checks a fitted box of a cluster with `num_points` points against the bounds.
    pub fn check(&self, fitted: &FittedBox, num_points: usize) -> Result<(), Rejection> {
        let l = fitted.length_m;
        let w = fitted.width_m;
        let h = fitted.height_m;
        if l < self.min_length_m {
            Err(Rejection::TooShort)
        } else if l > self.max_length_m {
            Err(Rejection::TooLong)
        } else if w < self.min_width_m {
            Err(Rejection::TooNarrow)
        } else if w > self.max_width_m {
            Err(Rejection::TooWide)
        } else if h < self.min_height_m {
            Err(Rejection::TooLow)
        } else if h > self.max_height_m {
            Err(Rejection::TooHigh)
        } else if num_points < self.min_points {
            Err(Rejection::TooFewPoints)
        } else if num_points > self.max_points {
            Err(Rejection::TooManyPoints)
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sized(l: f64, w: f64, h: f64) -> FittedBox {
        FittedBox {
            centre: [0.0; 3],
            length_m: l,
            width_m: w,
            height_m: h,
            yaw: 0.0,
            criterion_value: 0.0,
        }
    }

    #[test]
    fn accepts_small_car_and_bus_and_trailer() {
        let f = DimensionFilter::default();
        assert_eq!(f.check(&sized(3.0, 1.4, 1.2), 50), Ok(()));
        assert_eq!(f.check(&sized(12.0, 2.55, 3.2), 2000), Ok(()));
        assert_eq!(f.check(&sized(18.0, 2.6, 4.2), 5000), Ok(()));
    }

    #[test]
    fn rejects_pedestrian_pole_wall_and_sparse_clusters_with_reason() {
        let f = DimensionFilter::default();
        assert_eq!(f.check(&sized(0.6, 0.5, 1.8), 80), Err(Rejection::TooShort));
        assert_eq!(
            f.check(&sized(40.0, 0.3, 8.0), 9000),
            Err(Rejection::TooLong)
        );
        assert_eq!(
            f.check(&sized(4.0, 0.3, 1.5), 80),
            Err(Rejection::TooNarrow)
        );
        assert_eq!(f.check(&sized(6.0, 5.0, 2.0), 80), Err(Rejection::TooWide));
        assert_eq!(f.check(&sized(4.0, 1.8, 0.4), 80), Err(Rejection::TooLow));
        assert_eq!(f.check(&sized(4.0, 1.8, 7.0), 80), Err(Rejection::TooHigh));
        assert_eq!(
            f.check(&sized(4.0, 1.8, 1.5), 3),
            Err(Rejection::TooFewPoints)
        );
        assert_eq!(
            f.check(&sized(4.0, 1.8, 1.5), 300_000),
            Err(Rejection::TooManyPoints)
        );
    }
}
