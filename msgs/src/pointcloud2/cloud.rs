//! The decoded side of the codec: a structure-of-arrays cloud, owned by this crate so the interface
//! crate needs no algorithm crate. It has exactly the fields of `rsu_perception::cloud::Cloud`
//! (same names, types and channel rule), so the nodes convert between the two by moving the
//! vectors, without copying points.

/// A decoded point cloud in structure-of-arrays layout.
///
/// `xyz` is always present. The optional channels are either empty (the source had no such field) or
/// exactly `len()` long; [`Cloud::validate`] checks this invariant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// Point positions in the cloud's frame, metres.
    pub xyz: Vec<[f32; 3]>,
    /// Return intensity (sensor units), empty when absent.
    pub intensity: Vec<f32>,
    /// Laser ring (beam) index, empty when absent.
    pub ring: Vec<u16>,
    /// Per-point time offset from the cloud's stamp, nanoseconds, empty when absent.
    pub time_offset_ns: Vec<u32>,
}

/// A [`Cloud`] whose channel lengths disagree.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cloud channel `{channel}` has {len} values for {points} points")]
pub struct ChannelLengthError {
    /// The offending channel.
    pub channel: &'static str,
    /// Its length.
    pub len: usize,
    /// The number of points (`xyz.len()`).
    pub points: usize,
}

impl Cloud {
    /// An empty cloud with room for `n` points in every channel named by the flags.
    pub fn with_capacity(n: usize, intensity: bool, ring: bool, time: bool) -> Self {
        Self {
            xyz: Vec::with_capacity(n),
            intensity: Vec::with_capacity(if intensity { n } else { 0 }),
            ring: Vec::with_capacity(if ring { n } else { 0 }),
            time_offset_ns: Vec::with_capacity(if time { n } else { 0 }),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    /// Checks that every optional channel is empty or `len()` long.
    pub fn validate(&self) -> Result<(), ChannelLengthError> {
        let points = self.len();
        for (channel, len) in [
            ("intensity", self.intensity.len()),
            ("ring", self.ring.len()),
            ("time_offset_ns", self.time_offset_ns.len()),
        ] {
            if len != 0 && len != points {
                return Err(ChannelLengthError {
                    channel,
                    len,
                    points,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_short_channel() {
        let c = Cloud {
            xyz: vec![[0.0; 3]; 3],
            ring: vec![1; 4],
            ..Default::default()
        };
        let e = c.validate().unwrap_err();
        assert_eq!(e.channel, "ring");
        assert_eq!((e.len, e.points), (4, 3));
    }

    #[test]
    fn validate_accepts_absent_and_full_channels() {
        let c = Cloud {
            xyz: vec![[0.0; 3]; 2],
            intensity: vec![1.0; 2],
            ..Default::default()
        };
        c.validate().unwrap();
        Cloud::default().validate().unwrap();
    }
}
