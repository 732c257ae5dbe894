//! Deterministic ray-casting simulator of roadside-unit LiDARs at an intersection.
//!
//! ```text
//! Scenario (YAML) --> static scene prims (buildings, walls, shelters, poles, trees, parked cars)
//!                 --> Traffic (lanes, IDM, signals, Poisson arrivals)  --advance 100 ms-->
//!   per frame: objects (GT boxes) + body prims --> per sensor, per column chunk (rayon):
//!     azimuth-binned culling (bounding spheres in the sensor frame, with elevation bands)
//!     nearest hit of ground plane / boxes / cylinders (objects moved to each ray's time)
//!     dropout, range noise, min/max range --> Cloud (sensor frame) + per-point labels
//! ```
//!
//! Determinism: every random draw comes from a ChaCha8 stream keyed by `(seed, sensor, frame,
//! column chunk)` (traffic has its own stream), so the output does not depend on thread scheduling.
//! Ground truth: one object per body (a semi's tractor and trailer are two objects, as nuScenes
//! labels trailers separately), box at the frame stamp, `num_pts` over all sensors of the frame.
//! Per-point labels give the owning track id (0 = static scene), a ground flag and the true velocity.
//! With `sweep_motion` (default) a point sees its object where it is at the point's own time offset,
//! as a real spinning LiDAR does; rotation during the sweep is not modelled (translation only).

mod geom;
pub mod scenario;
mod scene;
pub mod sensor;
mod traffic;

use nalgebra::{Rotation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::Cloud;
use crate::labels::{DetectionBox, DetectionFile};
use crate::sync::{SensorCloud, SyncFrame};
pub use scenario::{BUILTIN_SCENARIOS, DEFAULT_SCENARIO, Scenario, ScenarioError, VehicleClass};
pub use sensor::{BeamPattern, LidarModel, SWEEP_PERIOD_NS};
pub use traffic::BodyKind;

use geom::GroundPlane;
use scene::{GROUND_REFLECTIVITY, Prim, STATIC_OWNER};

/// The seed `rsu simulate` uses when none is given.
pub const DEFAULT_SEED: u64 = 20_240_917;

/// Columns per culling bin.
const COLS_PER_BIN: usize = 8;
/// Columns per rayon work item (and per RNG stream).
const COLS_PER_CHUNK: usize = 64;

/// Errors setting up a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
}

/// Per-point ground truth, aligned with the points of a [`SensorFrame::cloud`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointLabels {
    /// Track id of the object hit, 0 for the static scene (ground included).
    pub track_id: Vec<u32>,
    /// True for ground returns.
    pub ground: Vec<bool>,
    /// True velocity of the surface point (site frame), m/s.
    pub velocity_mps: Vec<[f32; 3]>,
}

/// One sweep of one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFrame {
    /// Sensor name.
    pub sensor: String,
    /// Sweep start (header stamp), nanoseconds.
    pub stamp_ns: i64,
    /// Returns in the sensor frame (no-returns omitted), with `intensity`, `ring` (row) and
    /// `time_offset_ns` from the sweep start.
    pub cloud: Cloud,
    /// Column of each point in the organised `rows x cols` image.
    pub column: Vec<u16>,
    /// Rows of the organised image (beams).
    pub rows: u16,
    /// Columns of the organised image.
    pub cols: u16,
    /// Per-point ground truth.
    pub labels: PointLabels,
}

impl SensorFrame {
    /// The organised `rows x cols` cloud (row-major, as the Ouster driver publishes it), with
    /// all-zero points for no-returns: `(cloud, point_index_or_none)` per cell.
    pub fn organized(&self) -> (Cloud, Vec<Option<u32>>) {
        let (rows, cols) = (self.rows as usize, self.cols as usize);
        let n = rows * cols;
        let mut cloud = Cloud {
            xyz: vec![[0.0; 3]; n],
            intensity: vec![0.0; n],
            ring: (0..n).map(|i| (i / cols) as u16).collect(),
            time_offset_ns: vec![0; n],
        };
        let mut index = vec![None; n];
        // Time offsets of empty cells: the column's time (the driver reports it for every cell).
        let period = SWEEP_PERIOD_NS as f64 / cols as f64;
        for (i, t) in cloud.time_offset_ns.iter_mut().enumerate() {
            *t = ((i % cols) as f64 * period) as u32;
        }
        for i in 0..self.cloud.len() {
            let cell = self.cloud.ring[i] as usize * cols + self.column[i] as usize;
            cloud.xyz[cell] = self.cloud.xyz[i];
            cloud.intensity[cell] = self.cloud.intensity[i];
            cloud.time_offset_ns[cell] = self.cloud.time_offset_ns[i];
            index[cell] = Some(i as u32);
        }
        (cloud, index)
    }
}

/// State of one ground-truth object at the frame stamp.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectState {
    /// Stable track id (>= 1).
    pub track_id: u32,
    /// What it is.
    pub kind: BodyKind,
    /// Box centre, site frame, metres.
    pub center_m: [f64; 3],
    /// `[l, w, h]`, metres.
    pub size_lwh_m: [f64; 3],
    /// Heading about +z, radians.
    pub yaw_rad: f64,
    /// Velocity, site frame, m/s.
    pub velocity_mps: [f64; 3],
    /// Yaw rate, rad/s.
    pub yaw_rate_rps: f64,
    /// Box centre at the previous frame (equal to `center_m` on the first frame it exists).
    pub prev_center_m: [f64; 3],
    /// Heading at the previous frame.
    pub prev_yaw_rad: f64,
    /// Points on this object over all sensors of the frame.
    pub num_pts: u32,
    /// True for parked vehicles (never move).
    pub parked: bool,
}

impl ObjectState {
    /// nuScenes attribute of the object's motion state.
    pub fn attribute_name(&self) -> &'static str {
        let moving = self.velocity_mps[0].hypot(self.velocity_mps[1]) > 0.2;
        match self.kind {
            BodyKind::Pedestrian if moving => "pedestrian.moving",
            BodyKind::Pedestrian => "pedestrian.standing",
            BodyKind::Cyclist => "cycle.with_rider",
            _ if self.parked => "vehicle.parked",
            _ if moving => "vehicle.moving",
            _ => "vehicle.stopped",
        }
    }

    /// The nuScenes GT box of this object in frame `stamp_ns`.
    pub fn detection_box(&self, stamp_ns: i64) -> DetectionBox {
        DetectionBox {
            sample_token: DetectionFile::token(stamp_ns),
            translation: self.center_m,
            size: [self.size_lwh_m[1], self.size_lwh_m[0], self.size_lwh_m[2]],
            rotation: DetectionBox::rotation_from_yaw(self.yaw_rad),
            velocity: [self.velocity_mps[0], self.velocity_mps[1]],
            detection_name: self.kind.detection_name().to_string(),
            detection_score: -1.0,
            attribute_name: self.attribute_name().to_string(),
            track_id: Some(self.track_id.to_string()),
            num_pts: Some(self.num_pts),
            category: Some(self.kind.name().to_string()),
            heading_source: None,
        }
    }
}

/// One synchronised frame of every sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFrame {
    /// Frame index from 0.
    pub index: u32,
    /// Frame stamp: the stamp of the first sensor by name (the GT sample token).
    pub stamp_ns: i64,
    /// One sweep per sensor, in scenario order.
    pub sensors: Vec<SensorFrame>,
    /// Every object of the scene at `stamp_ns`, sorted by track id.
    pub objects: Vec<ObjectState>,
}

impl SimFrame {
    /// The frame's GT boxes (nuScenes format), sorted by track id.
    pub fn gt_boxes(&self) -> Vec<DetectionBox> {
        self.objects
            .iter()
            .map(|o| o.detection_box(self.stamp_ns))
            .collect()
    }
}

/// The frame's sweeps moved into the site frame with the extrinsics of `site` (sensor `i` of the
/// frame is sensor `i` of the site; sweeps without a site sensor are skipped): the input of
/// [`crate::discovery::Discoverer::process`], each cloud with its sensor's origin.
pub fn site_sync_frame(frame: &SimFrame, site: &SiteDescription) -> SyncFrame {
    let clouds = frame
        .sensors
        .iter()
        .zip(&site.sensors)
        .enumerate()
        .map(|(i, (s, mount))| {
            let site_from_sensor = mount.site_from_sensor();
            let xyz_site = s
                .cloud
                .xyz
                .iter()
                .map(|p| {
                    let q = site_from_sensor
                        * nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    [q.x as f32, q.y as f32, q.z as f32]
                })
                .collect();
            let o = site_from_sensor.translation.vector;
            SensorCloud {
                sensor: i as u8,
                xyz_site,
                origin_site: Some([o.x as f32, o.y as f32, o.z as f32]),
                time_s: s
                    .cloud
                    .time_offset_ns
                    .iter()
                    .map(|&t| ((s.stamp_ns - frame.stamp_ns + i64::from(t)) as f64 * 1e-9) as f32)
                    .collect(),
                intensity: s.cloud.intensity.clone(),
            }
        })
        .collect();
    SyncFrame {
        stamp_ns: frame.stamp_ns,
        clouds,
    }
}

/// A sensor's mounting as written to `site.yaml` and `/tf_static`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteSensor {
    /// Sensor name.
    pub name: String,
    /// LiDAR model.
    pub model: LidarModel,
    /// PointCloud2 topic.
    pub topic: String,
    /// Sensor frame id.
    pub frame_id: String,
    /// Position in the site frame, metres.
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw, degrees (site_from_sensor = Rz Ry Rx).
    pub rpy_deg: [f64; 3],
    /// The same rotation as a quaternion `[w, x, y, z]`.
    pub quaternion_wxyz: [f64; 4],
    /// Sweep start offset from the frame time, nanoseconds.
    pub stamp_offset_ns: i64,
}

/// The site description written to `DIR/site.yaml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteDescription {
    /// Scenario name.
    pub scenario: String,
    /// Fixed frame (z up, intersection centre at the origin).
    pub site_frame: String,
    /// The ground plane.
    pub ground: scenario::GroundSpec,
    /// Every sensor, in scenario order.
    pub sensors: Vec<SiteSensor>,
}

impl SiteSensor {
    /// `site_from_sensor` as an isometry.
    pub fn site_from_sensor(&self) -> nalgebra::Isometry3<f64> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
}

/// A sensor prepared for casting: static rays in both frames.
#[derive(Debug, Clone)]
struct Rig {
    site: SiteSensor,
    pattern: BeamPattern,
    origin: [f32; 3],
    /// Rows of `site_from_sensor`'s rotation.
    rot: [[f32; 3]; 3],
    /// Ray directions, column-major (`col * rows + row`), sensor frame.
    dirs_sensor: Vec<[f32; 3]>,
    /// The same in the site frame.
    dirs_site: Vec<[f32; 3]>,
    /// Sweep start relative to the frame time, seconds.
    rel_offset_s: f32,
}

/// A culling candidate: a primitive and the sensor-frame elevation band it can occupy.
#[derive(Debug, Clone, Copy)]
struct Cand {
    prim: u32,
    alt_lo: f32,
    alt_hi: f32,
}

/// Output of one column chunk.
#[derive(Debug, Default)]
struct ChunkOut {
    xyz: Vec<[f32; 3]>,
    intensity: Vec<f32>,
    ring: Vec<u16>,
    t_ns: Vec<u32>,
    column: Vec<u16>,
    owner: Vec<u32>,
    ground: Vec<bool>,
    site_xyz: Vec<[f32; 3]>,
}

/// The simulator: call [`Simulator::next_frame`] once per 100 ms frame.
#[derive(Debug)]
pub struct Simulator {
    scenario: Scenario,
    seed: u64,
    ground: GroundPlane,
    static_prims: Vec<Prim>,
    parked: Vec<ObjectState>,
    traffic: traffic::Traffic,
    rigs: Vec<Rig>,
    /// Index of the sensor whose stamp is the frame stamp (first by name).
    ref_sensor: usize,
    frame: u32,
}

impl Simulator {
    /// Prepares a simulation of `scenario` with `seed` and warms up its traffic.
    pub fn new(scenario: Scenario, seed: u64) -> Result<Self, SimError> {
        scenario.validate()?;
        let ground = GroundPlane {
            z0_m: scenario.ground.z0_m as f32,
            slope_x: scenario.ground.slope_x as f32,
            slope_y: scenario.ground.slope_y as f32,
        };
        let static_prims = scene::static_prims(&scenario.statics, &ground);
        let mut parked = Vec::new();
        // Which bays are taken and how their vehicles stand: a stream of its own, so scenarios
        // without occupancy or jitter draw nothing and their traffic is what it always was.
        let mut bay_rng = ChaCha8Rng::seed_from_u64(seed);
        bay_rng.set_stream(u64::MAX - 1);
        for s in &scenario.statics {
            if let scenario::StaticSpec::Parked {
                class,
                center_m,
                yaw_deg,
                occupancy,
                jitter_m,
            } = *s
            {
                if occupancy < 1.0 && bay_rng.gen_range(0.0..1.0) >= occupancy {
                    continue;
                }
                let (center_m, yaw_deg) = if jitter_m > 0.0 {
                    let along = bay_rng.gen_range(-jitter_m..=jitter_m);
                    let across = bay_rng.gen_range(-jitter_m..=jitter_m);
                    let turn = bay_rng.gen_range(-10.0 * jitter_m..=10.0 * jitter_m);
                    let (s, c) = yaw_deg.to_radians().sin_cos();
                    (
                        [
                            center_m[0] + along * c - across * s,
                            center_m[1] + along * s + across * c,
                        ],
                        yaw_deg + turn,
                    )
                } else {
                    (center_m, yaw_deg)
                };
                for part in traffic::parts(class) {
                    // Parts of a parked semi line up behind the tractor.
                    let yaw = yaw_deg.to_radians();
                    let back = part.offset_m + 0.5 * part.size_lwh_m[0]
                        - 0.5 * traffic::parts(class)[0].size_lwh_m[0];
                    let c = [
                        center_m[0] - back * yaw.cos(),
                        center_m[1] - back * yaw.sin(),
                    ];
                    let z =
                        ground.height_m(c[0] as f32, c[1] as f32) as f64 + 0.5 * part.size_lwh_m[2];
                    let id = parked.len() as u32 + 1;
                    parked.push(ObjectState {
                        track_id: id,
                        kind: part.kind,
                        center_m: [c[0], c[1], z],
                        size_lwh_m: part.size_lwh_m,
                        yaw_rad: yaw,
                        velocity_mps: [0.0; 3],
                        yaw_rate_rps: 0.0,
                        prev_center_m: [c[0], c[1], z],
                        prev_yaw_rad: yaw,
                        num_pts: 0,
                        parked: true,
                    });
                }
            }
        }
        let mut traffic_rng = ChaCha8Rng::seed_from_u64(seed);
        traffic_rng.set_stream(u64::MAX);
        let mut traffic = traffic::Traffic::new(&scenario, traffic_rng, parked.len() as u32 + 1);
        traffic.advance(scenario.warmup_s);

        let mut names: Vec<(&str, usize)> = scenario
            .sensors
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.as_str(), i))
            .collect();
        names.sort();
        let ref_sensor = names[0].1;
        let ref_offset = scenario.sensors[ref_sensor].stamp_offset_ns;
        let rigs = scenario
            .sensors
            .iter()
            .map(|s| {
                let mut pattern = s.model.pattern();
                if let Some(n) = s.range_noise_m {
                    pattern.range_noise_m = n as f32;
                }
                if let Some(d) = s.dropout {
                    pattern.dropout = d as f32;
                }
                let site = SiteSensor {
                    name: s.name.clone(),
                    model: s.model,
                    topic: s.topic.clone(),
                    frame_id: s.frame_id.clone(),
                    xyz_m: s.xyz_m,
                    rpy_deg: s.rpy_deg,
                    quaternion_wxyz: {
                        let [r, p, y] = s.rpy_deg.map(f64::to_radians);
                        let q = UnitQuaternion::from_euler_angles(r, p, y);
                        [q.w, q.i, q.j, q.k]
                    },
                    stamp_offset_ns: s.stamp_offset_ns,
                };
                let [r, p, y] = s.rpy_deg.map(f64::to_radians);
                let m = Rotation3::from_euler_angles(r, p, y);
                let rot = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)] as f32));
                let mut dirs_sensor = Vec::with_capacity(pattern.rows * pattern.cols);
                let mut dirs_site = Vec::with_capacity(pattern.rows * pattern.cols);
                for col in 0..pattern.cols {
                    for row in 0..pattern.rows {
                        let d = pattern.direction(row, col);
                        dirs_sensor.push(d);
                        dirs_site.push(mat_vec(&rot, d));
                    }
                }
                Rig {
                    origin: s.xyz_m.map(|v| v as f32),
                    rot,
                    dirs_sensor,
                    dirs_site,
                    rel_offset_s: ((s.stamp_offset_ns - ref_offset) as f64 * 1e-9) as f32,
                    site,
                    pattern,
                }
            })
            .collect();
        Ok(Simulator {
            scenario,
            seed,
            ground,
            static_prims,
            parked,
            traffic,
            rigs,
            ref_sensor,
            frame: 0,
        })
    }

    /// The site description (for `site.yaml` and `/tf_static`).
    pub fn site(&self) -> SiteDescription {
        SiteDescription {
            scenario: self.scenario.name.clone(),
            site_frame: self.scenario.site_frame.clone(),
            ground: self.scenario.ground,
            sensors: self.rigs.iter().map(|r| r.site.clone()).collect(),
        }
    }

    /// The scenario being simulated.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Beam pattern of sensor `i` (scenario order).
    pub fn pattern(&self, i: usize) -> &BeamPattern {
        &self.rigs[i].pattern
    }

    /// Simulates the next frame and advances the traffic by one sweep period.
    pub fn next_frame(&mut self) -> SimFrame {
        let index = self.frame;
        let frame_stamp = self.scenario.start_stamp_ns
            + index as i64 * SWEEP_PERIOD_NS
            + self.scenario.sensors[self.ref_sensor].stamp_offset_ns;
        let mut objects = self.objects_now();
        let prims = self.frame_prims(&objects);
        let ctx = CastCtx {
            prims: &prims,
            ground: &self.ground,
            sweep_motion: self.scenario.sweep_motion,
            seed: self.seed,
            frame: index,
        };
        let mut sensors: Vec<SensorFrame> = self
            .rigs
            .par_iter()
            .enumerate()
            .map(|(si, rig)| ctx.cast(si, rig, &objects))
            .collect();
        for (sf, rig) in sensors.iter_mut().zip(&self.rigs) {
            sf.stamp_ns = self.scenario.start_stamp_ns
                + index as i64 * SWEEP_PERIOD_NS
                + rig.site.stamp_offset_ns;
        }
        // num_pts over all sensors. Track id -> object index via the sorted order.
        for sf in &sensors {
            for &tid in sf.labels.track_id.iter().filter(|&&t| t != 0) {
                if let Ok(k) = objects.binary_search_by_key(&tid, |o| o.track_id) {
                    objects[k].num_pts += 1;
                }
            }
        }
        self.traffic.advance(SWEEP_PERIOD_NS as f64 * 1e-9);
        self.frame += 1;
        SimFrame {
            index,
            stamp_ns: frame_stamp,
            sensors,
            objects,
        }
    }

    /// The static scene plus the bodies of `objects` (owners = indices into `objects`).
    fn frame_prims(&self, objects: &[ObjectState]) -> Vec<Prim> {
        let mut prims = self.static_prims.clone();
        for (i, o) in objects.iter().enumerate() {
            let base = [
                o.center_m[0] as f32,
                o.center_m[1] as f32,
                (o.center_m[2] - 0.5 * o.size_lwh_m[2]) as f32,
            ];
            let v = o.velocity_mps.map(|x| x as f32);
            scene::push_body(&mut prims, o.kind, base, o.yaw_rad as f32, i as u32, v);
        }
        prims
    }

    /// Every object at the current time, sorted by track id.
    fn objects_now(&self) -> Vec<ObjectState> {
        let mut out = self.parked.clone();
        let eps = 0.05;
        for a in &self.traffic.agents {
            for (part, &track_id) in traffic::parts(a.class).iter().zip(&a.track_ids) {
                let now = self.traffic.part_pose(a.lane, a.s_front_m, part);
                let ahead = self
                    .traffic
                    .part_pose(a.lane, a.s_front_m + a.v_mps * eps, part);
                let prev = self.traffic.part_pose(a.lane, a.s_prev_frame_m, part);
                let z = |xy: [f64; 2]| {
                    self.ground.height_m(xy[0] as f32, xy[1] as f32) as f64
                        + 0.5 * part.size_lwh_m[2]
                };
                let (cz, az) = (z(now.center_xy), z(ahead.center_xy));
                out.push(ObjectState {
                    track_id,
                    kind: part.kind,
                    center_m: [now.center_xy[0], now.center_xy[1], cz],
                    size_lwh_m: part.size_lwh_m,
                    yaw_rad: now.yaw_rad,
                    velocity_mps: [
                        (ahead.center_xy[0] - now.center_xy[0]) / eps,
                        (ahead.center_xy[1] - now.center_xy[1]) / eps,
                        (az - cz) / eps,
                    ],
                    yaw_rate_rps: sensor::wrap_pi((ahead.yaw_rad - now.yaw_rad) as f32) as f64
                        / eps,
                    prev_center_m: [prev.center_xy[0], prev.center_xy[1], z(prev.center_xy)],
                    prev_yaw_rad: prev.yaw_rad,
                    num_pts: 0,
                    parked: false,
                });
            }
        }
        out.sort_by_key(|o| o.track_id);
        out
    }
}

/// Everything a sensor's cast needs from the frame.
struct CastCtx<'a> {
    prims: &'a [Prim],
    ground: &'a GroundPlane,
    sweep_motion: bool,
    seed: u64,
    frame: u32,
}

fn mat_vec(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

fn mat_t_vec(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|j| m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2])
}

impl CastCtx<'_> {
    /// Bins the primitives by the sensor columns they can cover.
    fn bins(&self, rig: &Rig) -> Vec<Vec<Cand>> {
        let p = &rig.pattern;
        let n_bins = p.cols.div_ceil(COLS_PER_BIN);
        let mut bins: Vec<Vec<Cand>> = vec![Vec::new(); n_bins];
        let sweep_s = SWEEP_PERIOD_NS as f32 * 1e-9 + rig.rel_offset_s.abs();
        for (i, prim) in self.prims.iter().enumerate() {
            let (c, r0) = prim.shape.bounding_sphere();
            let speed =
                (prim.velocity[0].powi(2) + prim.velocity[1].powi(2) + prim.velocity[2].powi(2))
                    .sqrt();
            let r =
                r0 + if self.sweep_motion {
                    speed * sweep_s
                } else {
                    0.0
                } + 0.01;
            let q = mat_t_vec(
                &rig.rot,
                [
                    c[0] - rig.origin[0],
                    c[1] - rig.origin[1],
                    c[2] - rig.origin[2],
                ],
            );
            let dist = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            if dist - r > p.max_range_m {
                continue;
            }
            let all = |bins: &mut Vec<Vec<Cand>>| {
                for b in bins.iter_mut() {
                    b.push(Cand {
                        prim: i as u32,
                        alt_lo: -10.0,
                        alt_hi: 10.0,
                    });
                }
            };
            if dist <= r {
                all(&mut bins);
                continue;
            }
            let elev = (q[2] / dist).clamp(-1.0, 1.0).asin();
            let beta = (r / dist).asin();
            let cand = Cand {
                prim: i as u32,
                alt_lo: elev - beta,
                alt_hi: elev + beta,
            };
            if elev.abs() + beta >= std::f32::consts::FRAC_PI_2 - 1e-3 {
                for b in bins.iter_mut() {
                    b.push(cand);
                }
                continue;
            }
            let half = (beta.sin() / elev.cos()).min(1.0).asin() + 1e-3;
            let az = q[1].atan2(q[0]);
            // Columns advance clockwise: the larger azimuth is the lower column.
            let c_lo = p.column_of_azimuth(az + half) as usize;
            let c_hi = p.column_of_azimuth(az - half) as usize;
            let (b_lo, b_hi) = (c_lo / COLS_PER_BIN, c_hi / COLS_PER_BIN);
            let mut b = b_lo;
            loop {
                bins[b].push(cand);
                if b == b_hi {
                    break;
                }
                b = (b + 1) % n_bins;
            }
        }
        bins
    }

    /// Casts every ray of one sensor.
    fn cast(&self, si: usize, rig: &Rig, objects: &[ObjectState]) -> SensorFrame {
        let p = &rig.pattern;
        let bins = self.bins(rig);
        let n_chunks = p.cols.div_ceil(COLS_PER_CHUNK);
        let chunks: Vec<ChunkOut> = (0..n_chunks)
            .into_par_iter()
            .map(|chunk| self.cast_chunk(si, rig, &bins, chunk))
            .collect();
        let n: usize = chunks.iter().map(|c| c.xyz.len()).sum();
        let mut cloud = Cloud::with_capacity(n, true, true, true);
        let mut column = Vec::with_capacity(n);
        let mut labels = PointLabels {
            track_id: Vec::with_capacity(n),
            ground: Vec::with_capacity(n),
            velocity_mps: Vec::with_capacity(n),
        };
        for c in chunks {
            cloud.xyz.extend_from_slice(&c.xyz);
            cloud.intensity.extend_from_slice(&c.intensity);
            cloud.ring.extend_from_slice(&c.ring);
            cloud.time_offset_ns.extend_from_slice(&c.t_ns);
            column.extend_from_slice(&c.column);
            labels.ground.extend_from_slice(&c.ground);
            for (k, &owner) in c.owner.iter().enumerate() {
                if owner == STATIC_OWNER {
                    labels.track_id.push(0);
                    labels.velocity_mps.push([0.0; 3]);
                } else {
                    let o = &objects[owner as usize];
                    labels.track_id.push(o.track_id);
                    // Rigid-body velocity at the point: v + omega x r.
                    let s = c.site_xyz[k];
                    let (rx, ry) = (s[0] as f64 - o.center_m[0], s[1] as f64 - o.center_m[1]);
                    let w = o.yaw_rate_rps;
                    labels.velocity_mps.push([
                        (o.velocity_mps[0] - w * ry) as f32,
                        (o.velocity_mps[1] + w * rx) as f32,
                        o.velocity_mps[2] as f32,
                    ]);
                }
            }
        }
        SensorFrame {
            sensor: rig.site.name.clone(),
            stamp_ns: 0,
            cloud,
            column,
            rows: p.rows as u16,
            cols: p.cols as u16,
            labels,
        }
    }

    fn cast_chunk(&self, si: usize, rig: &Rig, bins: &[Vec<Cand>], chunk: usize) -> ChunkOut {
        let p = &rig.pattern;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(((si as u64) << 56) | ((self.frame as u64) << 16) | chunk as u64);
        let normal = rand_distr::StandardNormal;
        let mut out = ChunkOut::default();
        let o = rig.origin;
        let max_r = p.max_range_m;
        let col_end = ((chunk + 1) * COLS_PER_CHUNK).min(p.cols);
        for col in chunk * COLS_PER_CHUNK..col_end {
            let cands = &bins[col / COLS_PER_BIN];
            for row in 0..p.rows {
                let idx = col * p.rows + row;
                let d = rig.dirs_site[idx];
                let alt = p.altitude_rad[row];
                let t_ns = p.time_offset_ns(row, col);
                let dt = if self.sweep_motion {
                    t_ns as f32 * 1e-9 + rig.rel_offset_s
                } else {
                    0.0
                };
                let mut best = self.ground.intersect(o, d, max_r);
                let mut owner = STATIC_OWNER;
                let mut is_ground = best.is_some();
                let mut refl = GROUND_REFLECTIVITY;
                for cand in cands {
                    if alt < cand.alt_lo || alt > cand.alt_hi {
                        continue;
                    }
                    let prim = &self.prims[cand.prim as usize];
                    let v = prim.velocity;
                    let oe = [o[0] - v[0] * dt, o[1] - v[1] * dt, o[2] - v[2] * dt];
                    let limit = best.map_or(max_r, |h| h.range_m);
                    if let Some(h) = prim.shape.intersect(oe, d, limit) {
                        best = Some(h);
                        owner = prim.owner;
                        is_ground = false;
                        refl = prim.reflectivity;
                    }
                }
                let Some(hit) = best else { continue };
                if rng.r#gen::<f32>() < p.dropout {
                    continue;
                }
                let noise: f32 = rng.sample(normal);
                let r = hit.range_m + p.range_noise_m * noise;
                if r < p.min_range_m || r > max_r {
                    continue;
                }
                let ds = rig.dirs_sensor[idx];
                out.xyz.push([ds[0] * r, ds[1] * r, ds[2] * r]);
                // Photon-count-like intensity: reflectivity x incidence over a soft range falloff.
                let rr = hit.range_m / 20.0;
                out.intensity
                    .push(4000.0 * refl * hit.cos_incidence.max(0.05) / (1.0 + rr * rr));
                out.ring.push(row as u16);
                out.t_ns.push(t_ns);
                out.column.push(col as u16);
                out.owner.push(owner);
                out.ground.push(is_ground);
                let hr = hit.range_m;
                out.site_xyz
                    .push([o[0] + d[0] * hr, o[1] + d[1] * hr, o[2] + d[2] * hr]);
            }
        }
        out
    }
}

/// Brute-force nearest hit (no culling) of a site-frame ray at time offset `dt_s`: the test oracle.
#[cfg(test)]
fn brute_force_range(
    prims: &[Prim],
    ground: &GroundPlane,
    o: [f32; 3],
    d: [f32; 3],
    dt_s: f32,
    max_r: f32,
) -> Option<f32> {
    let mut best = ground.intersect(o, d, max_r).map(|h| h.range_m);
    for prim in prims {
        let v = prim.velocity;
        let oe = [o[0] - v[0] * dt_s, o[1] - v[1] * dt_s, o[2] - v[2] * dt_s];
        if let Some(h) = prim.shape.intersect(oe, d, best.unwrap_or(max_r)) {
            best = Some(h.range_m);
        }
    }
    best
}

#[cfg(test)]
mod tests;
