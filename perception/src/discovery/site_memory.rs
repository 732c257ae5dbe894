//! Site memory: what a site's earlier recordings say about its permanent structure.
//!
//! A bus shelter, a kiosk or a parked trailer that never leaves can be as solid and as car-shaped
//! as a vehicle in every frame; one recording cannot tell them apart. Recordings of the same site on
//! other days can: a structure is there in every one of them with *the same box* (the same place,
//! size and heading to a few centimetres, since the sensors and the structure have not moved),
//! while a parking bay holds a different vehicle, or the same one parked a little differently, or
//! nothing, from one recording to the next.
//!
//! ```text
//! each recording: discovered objects per frame ─► SiteObservation (static candidates: objects
//!     found at one place in most frames, their mean box) ─► SiteMemory::add_recording
//! SiteMemory: landmarks, each with one box per recording it was static in
//! labeling: an object on a landmark that was static in `persistence` (3 of 4) of the recordings,
//!     always with the same box, is site structure and is dropped (FrameStats::site_structure)
//! ```
//!
//! The filter reads only the memory as loaded (earlier recordings), so a live node and `rsu label`
//! given the same file label alike; the run's own observation is added when it ends and saved for
//! the next. Assumptions and where it fails: the sensors have not moved between recordings (a
//! re-calibrated site needs a new memory); a vehicle that parks at exactly the same place in most
//! recordings (within `max_centre_spread_m` and `max_yaw_spread_deg`) is taken for structure; a
//! structure hidden behind traffic in most frames of a recording counts as absent from it, which
//! keeps it a (false) vehicle rather than dropping a real one; a recording shorter than a red
//! phase sees the cars waiting at the stop line stand still throughout (record longer than a
//! signal cycle). Nothing is filtered until the memory holds `min_recordings` recordings of at
//! least `min_frames` frames.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::boxfit::FittedBox;
use crate::params::{ParamError, at_least, in_range, positive};

/// Version of the site-memory file.
pub const SITE_MEMORY_VERSION: u32 = 1;

/// Parameters of the site memory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SiteMemoryParams {
    /// Two boxes are at one place when their BEV centres are at most this far apart, metres.
    pub match_m: f64,
    /// A recording votes only when it has at least this many frames.
    pub min_frames: u32,
    /// An object is static in a recording when it is found at one place in at least this share of
    /// the recording's frames.
    pub present_share: f64,
    /// Nothing is filtered before the memory holds this many recordings.
    pub min_recordings: u32,
    /// A landmark is structure when it was static in at least this share of the recordings ...
    pub persistence: f64,
    /// ... with its box centre within this of its mean in every one of them, metres, ...
    pub max_centre_spread_m: f64,
    /// ... its length and width within this of their means, metres, ...
    pub max_size_spread_m: f64,
    /// ... and its heading (modulo pi) within this of its mean, degrees.
    pub max_yaw_spread_deg: f64,
}

impl Default for SiteMemoryParams {
    fn default() -> Self {
        Self {
            match_m: 1.0,
            min_frames: 50,
            present_share: 0.6,
            min_recordings: 3,
            persistence: 0.75,
            max_centre_spread_m: 0.1,
            max_size_spread_m: 0.4,
            max_yaw_spread_deg: 2.0,
        }
    }
}

impl SiteMemoryParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range("match_m", self.match_m, 0.05, 5.0)?;
        at_least("min_frames", u64::from(self.min_frames), 1)?;
        in_range("present_share", self.present_share, 0.05, 1.0)?;
        at_least("min_recordings", u64::from(self.min_recordings), 1)?;
        in_range("persistence", self.persistence, 0.05, 1.0)?;
        positive("max_centre_spread_m", self.max_centre_spread_m)?;
        positive("max_size_spread_m", self.max_size_spread_m)?;
        in_range("max_yaw_spread_deg", self.max_yaw_spread_deg, 0.0, 90.0)
    }
}

/// A box as the memory keeps it (site frame, BEV plus height).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StaticBox {
    /// BEV centre `[x, y]`, metres.
    pub centre_m: [f64; 2],
    /// Length, metres.
    pub length_m: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Height, metres.
    pub height_m: f64,
    /// Heading of the length axis modulo pi, radians, in `(-pi/2, pi/2]`.
    pub yaw_rad: f64,
}

impl StaticBox {
    fn of(b: &FittedBox) -> Self {
        Self {
            centre_m: [b.centre[0], b.centre[1]],
            length_m: b.length_m,
            width_m: b.width_m,
            height_m: b.height_m,
            yaw_rad: axis_angle(b.yaw),
        }
    }

    fn distance_m(&self, c: [f64; 2]) -> f64 {
        (self.centre_m[0] - c[0]).hypot(self.centre_m[1] - c[1])
    }
}

/// The index of the box of `boxes` nearest to `c` within `max_m` among those `free` accepts.
fn nearest(
    boxes: &[StaticBox],
    c: [f64; 2],
    max_m: f64,
    free: impl Fn(usize) -> bool,
) -> Option<usize> {
    boxes
        .iter()
        .enumerate()
        .map(|(i, b)| (i, b.distance_m(c)))
        .filter(|&(i, d)| d <= max_m && free(i))
        .min_by(|a, z| a.1.total_cmp(&z.1))
        .map(|(i, _)| i)
}

/// An angle modulo pi in `(-pi/2, pi/2]`.
fn axis_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(PI);
    if r > 0.5 * PI {
        r -= PI;
    }
    r
}

/// Running sums of boxes, with headings averaged modulo pi (on the doubled angle).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BoxSum {
    n: u32,
    x: f64,
    y: f64,
    l: f64,
    w: f64,
    h: f64,
    cos2: f64,
    sin2: f64,
}

impl BoxSum {
    fn add(&mut self, b: &StaticBox) {
        self.n += 1;
        self.x += b.centre_m[0];
        self.y += b.centre_m[1];
        self.l += b.length_m;
        self.w += b.width_m;
        self.h += b.height_m;
        self.cos2 += (2.0 * b.yaw_rad).cos();
        self.sin2 += (2.0 * b.yaw_rad).sin();
    }

    fn mean(&self) -> StaticBox {
        let n = f64::from(self.n.max(1));
        StaticBox {
            centre_m: [self.x / n, self.y / n],
            length_m: self.l / n,
            width_m: self.w / n,
            height_m: self.h / n,
            yaw_rad: axis_angle(0.5 * self.sin2.atan2(self.cos2)),
        }
    }
}

/// One place the memory knows: the mean box of each recording it was static in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// One box per recording the landmark was static in, in recording order.
    pub boxes: Vec<StaticBox>,
}

impl Landmark {
    fn mean(&self) -> StaticBox {
        let mut s = BoxSum::default();
        self.boxes.iter().for_each(|b| s.add(b));
        s.mean()
    }

    /// True when every box lies within the spreads of the boxes' mean.
    fn is_rigid(&self, p: &SiteMemoryParams) -> bool {
        let m = self.mean();
        let yaw_tol = p.max_yaw_spread_deg.to_radians();
        self.boxes.iter().all(|b| {
            b.distance_m(m.centre_m) <= p.max_centre_spread_m
                && (b.length_m - m.length_m).abs() <= p.max_size_spread_m
                && (b.width_m - m.width_m).abs() <= p.max_size_spread_m
                && axis_angle(b.yaw_rad - m.yaw_rad).abs() <= yaw_tol
        })
    }
}

/// Errors reading a site-memory file.
#[derive(Debug, thiserror::Error)]
pub enum SiteMemoryError {
    /// Not JSON of the expected shape.
    #[error("not a site memory: {0}")]
    Json(#[from] serde_json::Error),
    /// A version this build does not read.
    #[error(
        "site memory version {found} is not supported (this build reads {SITE_MEMORY_VERSION})"
    )]
    Version {
        /// The file's version.
        found: u32,
    },
    /// A landmark with more boxes than the memory has recordings, or none.
    #[error("landmark {index} has {boxes} boxes for {recordings} recordings")]
    Inconsistent {
        /// The landmark's index.
        index: usize,
        /// Its boxes.
        boxes: usize,
        /// The memory's recordings.
        recordings: u32,
    },
}

/// What a site's earlier recordings remember (saved as `site_memory.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteMemory {
    /// File version ([`SITE_MEMORY_VERSION`]).
    pub version: u32,
    /// Recordings that voted (at least `min_frames` frames each).
    pub recordings: u32,
    /// The places objects were static at in at least one recording.
    pub landmarks: Vec<Landmark>,
}

impl Default for SiteMemory {
    fn default() -> Self {
        Self::new()
    }
}

impl SiteMemory {
    /// An empty memory (no recording yet).
    pub fn new() -> Self {
        Self {
            version: SITE_MEMORY_VERSION,
            recordings: 0,
            landmarks: Vec::new(),
        }
    }

    /// Reads a memory from its JSON; the error says what is wrong.
    pub fn from_json(text: &str) -> Result<Self, SiteMemoryError> {
        let m: Self = serde_json::from_str(text)?;
        if m.version != SITE_MEMORY_VERSION {
            return Err(SiteMemoryError::Version { found: m.version });
        }
        for (index, l) in m.landmarks.iter().enumerate() {
            if l.boxes.is_empty() || l.boxes.len() > m.recordings as usize {
                return Err(SiteMemoryError::Inconsistent {
                    index,
                    boxes: l.boxes.len(),
                    recordings: m.recordings,
                });
            }
        }
        Ok(m)
    }

    /// The memory as pretty JSON.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }

    /// True when `b` sits on a landmark the memory holds for permanent structure: static in at
    /// least `persistence` of at least `min_recordings` recordings, rigid (the same box each
    /// time), and `b` agrees with that box in size.
    pub fn is_structure(&self, b: &FittedBox, p: &SiteMemoryParams) -> bool {
        if self.recordings < p.min_recordings {
            return false;
        }
        let need = (p.persistence * f64::from(self.recordings) - 1e-9).ceil() as usize;
        let c = [b.centre[0], b.centre[1]];
        self.landmarks.iter().any(|l| {
            if l.boxes.len() < need.max(1) {
                return false;
            }
            let m = l.mean();
            m.distance_m(c) <= p.match_m
                && (b.length_m - m.length_m).abs() <= 2.0 * p.max_size_spread_m
                && (b.width_m - m.width_m).abs() <= 2.0 * p.max_size_spread_m
                && l.is_rigid(p)
        })
    }

    /// Landmarks the memory holds for structure (as [`Self::is_structure`] decides), their mean boxes.
    pub fn structures(&self, p: &SiteMemoryParams) -> Vec<StaticBox> {
        self.landmarks
            .iter()
            .map(Landmark::mean)
            .filter(|m| {
                let b = FittedBox {
                    centre: [m.centre_m[0], m.centre_m[1], 0.0],
                    length_m: m.length_m,
                    width_m: m.width_m,
                    height_m: m.height_m,
                    yaw: m.yaw_rad,
                    criterion_value: 0.0,
                };
                self.is_structure(&b, p)
            })
            .collect()
    }

    /// Adds one recording's observation: each of its static objects joins the nearest landmark
    /// within `match_m` that has no box of this recording yet, or starts a new one. A recording
    /// of fewer than `min_frames` frames is not counted (returns false).
    pub fn add_recording(&mut self, obs: &SiteObservation, p: &SiteMemoryParams) -> bool {
        if obs.frames < p.min_frames {
            return false;
        }
        let means: Vec<StaticBox> = self.landmarks.iter().map(Landmark::mean).collect();
        let mut taken = vec![false; self.landmarks.len()];
        for b in obs.static_boxes(p) {
            match nearest(&means, b.centre_m, p.match_m, |i| !taken[i]) {
                Some(i) => {
                    taken[i] = true;
                    self.landmarks[i].boxes.push(b);
                }
                None => self.landmarks.push(Landmark { boxes: vec![b] }),
            }
        }
        self.recordings += 1;
        true
    }
}

/// A place objects were found at during one recording.
#[derive(Debug, Clone, PartialEq)]
struct Candidate {
    sum: BoxSum,
    first_frame: u32,
    last_frame: u32,
}

/// A candidate seen in fewer than half its frames after this many is forgotten (moving traffic).
const FORGET_AFTER_FRAMES: u32 = 50;

/// One recording's observation of its site: which places held an object in most frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SiteObservation {
    frames: u32,
    match_m: f64,
    candidates: Vec<Candidate>,
}

impl SiteObservation {
    /// An empty observation matching boxes within `p.match_m`.
    pub fn new(p: &SiteMemoryParams) -> Self {
        Self {
            frames: 0,
            match_m: p.match_m,
            candidates: Vec::new(),
        }
    }

    /// Frames observed.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Takes one frame's boxes (every object discovered, structure or not).
    pub fn observe<'a>(&mut self, boxes: impl IntoIterator<Item = &'a FittedBox>) {
        let frame = self.frames;
        let mut means: Vec<StaticBox> = self.candidates.iter().map(|c| c.sum.mean()).collect();
        for fb in boxes {
            let b = StaticBox::of(fb);
            let free = |i: usize| self.candidates[i].last_frame != frame;
            match nearest(&means, b.centre_m, self.match_m, free) {
                Some(i) => {
                    let c = &mut self.candidates[i];
                    c.sum.add(&b);
                    c.last_frame = frame;
                    means[i] = c.sum.mean();
                }
                _ => {
                    let mut sum = BoxSum::default();
                    sum.add(&b);
                    self.candidates.push(Candidate {
                        sum,
                        first_frame: frame,
                        last_frame: frame,
                    });
                    means.push(b);
                }
            }
        }
        self.frames += 1;
        let now = self.frames;
        self.candidates.retain(|c| {
            let age = now - c.first_frame;
            age <= FORGET_AFTER_FRAMES || 2 * c.sum.n >= age
        });
    }

    /// The mean boxes of the places held in at least `present_share` of the frames.
    pub fn static_boxes(&self, p: &SiteMemoryParams) -> Vec<StaticBox> {
        let need = p.present_share * f64::from(self.frames);
        self.candidates
            .iter()
            .filter(|c| f64::from(c.sum.n) >= need && c.sum.n > 0)
            .map(|c| c.sum.mean())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fb(x: f64, y: f64, l: f64, w: f64, yaw_deg: f64) -> FittedBox {
        FittedBox {
            centre: [x, y, 1.0],
            length_m: l,
            width_m: w,
            height_m: 2.5,
            yaw: yaw_deg.to_radians(),
            criterion_value: 0.0,
        }
    }

    /// One recording of `frames` frames: a shelter at (10, 5) every frame, a parked car at
    /// `car` every frame (if any), and a car driving along y = 0 at 1.5 m per frame.
    fn recording(frames: u32, car: Option<[f64; 3]>) -> SiteObservation {
        let p = SiteMemoryParams::default();
        let mut obs = SiteObservation::new(&p);
        for k in 0..frames {
            let mut boxes = vec![
                fb(10.0, 5.0, 4.5, 1.6, 90.0 + 0.3 * ((k % 3) as f64 - 1.0)),
                fb(-40.0 + 1.5 * f64::from(k), 0.0, 4.5, 1.8, 0.0),
            ];
            if let Some([x, y, yaw]) = car {
                boxes.push(fb(x, y, 4.4, 1.8, yaw));
            }
            obs.observe(&boxes);
        }
        obs
    }

    #[test]
    fn a_static_place_is_kept_and_passing_traffic_is_not() {
        let obs = recording(100, Some([0.0, -5.0, 0.0]));
        let s = obs.static_boxes(&SiteMemoryParams::default());
        assert_eq!(s.len(), 2, "{s:?}");
        assert!(s.iter().any(|b| b.distance_m([10.0, 5.0]) < 0.01));
        // The shelter's heading is near 90 degrees, which modulo pi is the axis (-pi/2, pi/2].
        let shelter = s.iter().find(|b| b.distance_m([10.0, 5.0]) < 0.01).unwrap();
        assert!(
            (shelter.yaw_rad.abs() - 0.5 * PI).abs() < 0.01,
            "{shelter:?}"
        );
        // Forgetting bounds what a recording keeps: the moving car's places are gone.
        assert!(obs.candidates.len() <= 2 + FORGET_AFTER_FRAMES as usize + 1);
    }

    #[test]
    fn a_rigid_landmark_in_every_recording_is_structure_a_parking_bay_is_not() {
        let p = SiteMemoryParams::default();
        let mut m = SiteMemory::new();
        // The same bay holds a car in every recording, parked a little differently each time.
        let bay = [[0.0, -5.0, 0.0], [0.5, -5.1, 2.0], [-0.3, -4.9, 178.0]];
        for car in bay {
            let before = m.clone();
            assert!(!m.is_structure(&fb(10.0, 5.0, 4.5, 1.6, 90.0), &p));
            assert_eq!(before.recordings, m.recordings);
            assert!(m.add_recording(&recording(100, Some(car)), &p));
        }
        assert_eq!(m.recordings, 3);
        assert!(m.is_structure(&fb(10.05, 5.0, 4.5, 1.6, -89.5), &p));
        assert!(!m.is_structure(&fb(0.0, -5.0, 4.4, 1.8, 0.0), &p));
        // A different object at the shelter's place (much longer) is not the shelter.
        assert!(!m.is_structure(&fb(10.0, 5.0, 8.0, 2.5, 90.0), &p));
        assert_eq!(m.structures(&p).len(), 1);
        // A round trip through the file keeps every decision.
        let back = SiteMemory::from_json(&m.to_json().unwrap()).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn a_car_parked_identically_every_time_is_taken_for_structure() {
        // The stated failure mode: nothing in the memory tells it from a shelter.
        let p = SiteMemoryParams::default();
        let mut m = SiteMemory::new();
        for _ in 0..3 {
            m.add_recording(&recording(100, Some([0.0, -5.0, 0.0])), &p);
        }
        assert!(m.is_structure(&fb(0.0, -5.0, 4.4, 1.8, 0.0), &p));
    }

    #[test]
    fn short_recordings_and_absences_do_not_make_structure() {
        let p = SiteMemoryParams::default();
        let mut m = SiteMemory::new();
        assert!(
            !m.add_recording(&recording(10, None), &p),
            "too short to vote"
        );
        assert_eq!(m.recordings, 0);
        // The car is in two of three recordings: not persistent.
        m.add_recording(&recording(100, Some([0.0, -5.0, 0.0])), &p);
        m.add_recording(&recording(100, None), &p);
        m.add_recording(&recording(100, Some([0.0, -5.0, 0.0])), &p);
        assert!(!m.is_structure(&fb(0.0, -5.0, 4.4, 1.8, 0.0), &p));
        assert!(m.is_structure(&fb(10.0, 5.0, 4.5, 1.6, 90.0), &p));
    }

    #[test]
    fn bad_files_are_named() {
        assert!(matches!(
            SiteMemory::from_json("{\"version\": 9, \"recordings\": 0, \"landmarks\": []}"),
            Err(SiteMemoryError::Version { found: 9 })
        ));
        let bad = r#"{"version": 1, "recordings": 1, "landmarks": [{"boxes": []}]}"#;
        let e = SiteMemory::from_json(bad).unwrap_err();
        assert!(e.to_string().contains("landmark 0 has 0 boxes"), "{e}");
        assert!(matches!(
            SiteMemory::from_json("[]"),
            Err(SiteMemoryError::Json(_))
        ));
    }

    #[test]
    fn params_out_of_range_name_the_key() {
        let p = SiteMemoryParams {
            present_share: 1.5,
            ..SiteMemoryParams::default()
        };
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .contains("present_share")
        );
        assert!(SiteMemoryParams::default().validate().is_ok());
    }
}
