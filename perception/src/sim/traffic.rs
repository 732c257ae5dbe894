//! Traffic: road users following lane polylines with the Intelligent Driver Model (car following,
//! stop-and-go at signalled stop lines, curvature speed limits on turns), Poisson arrivals per lane.
//! Deterministic: one ChaCha stream, agents updated synchronously in spawn order.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::scenario::{LaneSpec, Scenario, SignalSpec, VehicleClass};

/// Simulation sub-step, seconds (two per 10 Hz frame).
pub(crate) const SUBSTEP_S: f64 = 0.05;
/// Lateral acceleration allowed on curves, m/s^2.
const LATERAL_ACCEL_MPS2: f64 = 2.0;
/// Gap between a semi's tractor and its trailer, metres.
const SEMI_GAP_M: f64 = 0.3;

/// A lane polyline densified with rounded corners.
#[derive(Debug, Clone)]
pub(crate) struct Path {
    pts: Vec<[f64; 2]>,
    s: Vec<f64>,
    /// Radius of curvature at each point (infinite on straights).
    radius_m: Vec<f64>,
}

impl Path {
    /// Builds the path through `waypoints`, rounding each corner with an arc of radius `turn_radius_m`
    /// (shrunk when the adjacent segments are too short).
    pub(crate) fn new(waypoints: &[[f64; 2]], turn_radius_m: f64) -> Self {
        let mut pts = vec![waypoints[0]];
        let mut radius = vec![f64::INFINITY];
        let n = waypoints.len();
        for i in 1..n - 1 {
            let (p0, p1, p2) = (waypoints[i - 1], waypoints[i], waypoints[i + 1]);
            let (a, la) = unit_len([p1[0] - p0[0], p1[1] - p0[1]]);
            let (b, lb) = unit_len([p2[0] - p1[0], p2[1] - p1[1]]);
            let phi = (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1]);
            if phi.abs() < 1e-3 {
                pts.push(p1);
                radius.push(f64::INFINITY);
                continue;
            }
            let half_tan = (phi.abs() / 2.0).tan();
            let d = (turn_radius_m * half_tan).min(0.49 * la).min(0.49 * lb);
            let r = d / half_tan;
            let t1 = [p1[0] - a[0] * d, p1[1] - a[1] * d];
            let ha = a[1].atan2(a[0]);
            let left = [-a[1], a[0]];
            let sign = phi.signum();
            let c = [t1[0] + sign * r * left[0], t1[1] + sign * r * left[1]];
            let steps = ((r * phi.abs()) / 0.5).ceil().max(2.0) as usize;
            for k in 0..=steps {
                let h = ha + phi * k as f64 / steps as f64;
                let p = [c[0] + sign * r * h.sin(), c[1] - sign * r * h.cos()];
                pts.push(p);
                radius.push(r);
            }
        }
        pts.push(waypoints[n - 1]);
        radius.push(f64::INFINITY);
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                let q = pts[i - 1];
                acc += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            }
            s.push(acc);
        }
        Path {
            pts,
            s,
            radius_m: radius,
        }
    }

    /// Total length, metres.
    pub(crate) fn length_m(&self) -> f64 {
        self.s[self.s.len() - 1]
    }

    /// Index of the segment containing arc length `s` (clamped to the first/last segment).
    fn segment(&self, s: f64) -> usize {
        let i = self.s.partition_point(|&x| x <= s);
        i.clamp(1, self.pts.len() - 1) - 1
    }

    /// The point at arc length `s`; beyond the ends the first/last segment is extended.
    pub(crate) fn point_at(&self, s: f64) -> [f64; 2] {
        let i = self.segment(s);
        let (p, q) = (self.pts[i], self.pts[i + 1]);
        let len = (self.s[i + 1] - self.s[i]).max(1e-9);
        let f = (s - self.s[i]) / len;
        [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]
    }

    /// Speed allowed by curvature at `s`, m/s.
    fn curve_speed_mps(&self, s: f64) -> f64 {
        let i = self.segment(s);
        let r = self.radius_m[i].min(self.radius_m[i + 1]);
        (LATERAL_ACCEL_MPS2 * r).sqrt()
    }
}

fn unit_len(v: [f64; 2]) -> ([f64; 2], f64) {
    let l = (v[0] * v[0] + v[1] * v[1]).sqrt().max(1e-12);
    ([v[0] / l, v[1] / l], l)
}

/// One ground-truth body of a road user: its place along the agent and its box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Part {
    /// Distance from the agent's front to this body's front, metres.
    pub offset_m: f64,
    /// Body size `[l, w, h]`, metres.
    pub size_lwh_m: [f64; 3],
    /// The body's own class (a semi's trailer is `Trailer`).
    pub kind: BodyKind,
}

/// What a ground-truth object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BodyKind {
    /// Passenger car.
    Car,
    /// Van.
    Van,
    /// Rigid truck.
    Truck,
    /// Bus.
    Bus,
    /// Semi tractor.
    Tractor,
    /// Semi trailer.
    Trailer,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist with bicycle.
    Cyclist,
}

impl BodyKind {
    /// nuScenes detection name: every wheeled vehicle is `car`.
    pub fn detection_name(self) -> &'static str {
        match self {
            BodyKind::Pedestrian => "pedestrian",
            BodyKind::Cyclist => "bicycle",
            _ => crate::labels::VEHICLE,
        }
    }

    /// The fine class name (`car`, `van`, `truck`, `bus`, `tractor`, `trailer`, `pedestrian`,
    /// `cyclist`).
    pub fn name(self) -> &'static str {
        match self {
            BodyKind::Car => "car",
            BodyKind::Van => "van",
            BodyKind::Truck => "truck",
            BodyKind::Bus => "bus",
            BodyKind::Tractor => "tractor",
            BodyKind::Trailer => "trailer",
            BodyKind::Pedestrian => "pedestrian",
            BodyKind::Cyclist => "cyclist",
        }
    }

    /// True for wheeled vehicles.
    pub fn is_vehicle(self) -> bool {
        !matches!(self, BodyKind::Pedestrian | BodyKind::Cyclist)
    }
}

/// Bodies of a class, front to back.
pub(crate) fn parts(class: VehicleClass) -> Vec<Part> {
    let one = |kind, l, w, h| {
        vec![Part {
            offset_m: 0.0,
            size_lwh_m: [l, w, h],
            kind,
        }]
    };
    match class {
        VehicleClass::Car => one(BodyKind::Car, 4.5, 1.8, 1.5),
        VehicleClass::Van => one(BodyKind::Van, 5.2, 2.0, 2.2),
        VehicleClass::Truck => one(BodyKind::Truck, 8.0, 2.5, 3.2),
        VehicleClass::Bus => one(BodyKind::Bus, 12.0, 2.55, 3.2),
        VehicleClass::Semi => vec![
            Part {
                offset_m: 0.0,
                size_lwh_m: [5.0, 2.5, 3.6],
                kind: BodyKind::Tractor,
            },
            Part {
                offset_m: 5.0 + SEMI_GAP_M,
                size_lwh_m: [13.6, 2.55, 4.0],
                kind: BodyKind::Trailer,
            },
        ],
        VehicleClass::Pedestrian => one(BodyKind::Pedestrian, 0.6, 0.6, 1.75),
        VehicleClass::Cyclist => one(BodyKind::Cyclist, 1.8, 0.6, 1.7),
    }
}

/// IDM parameters: (max accel, comfortable decel, time headway, standstill gap, speed cap, speed
/// factor range).
fn driver(class: VehicleClass) -> (f64, f64, f64, f64, f64, (f64, f64)) {
    match class {
        VehicleClass::Car | VehicleClass::Van => (1.6, 2.5, 1.4, 2.0, 15.0, (0.85, 1.05)),
        VehicleClass::Truck | VehicleClass::Bus => (1.0, 2.0, 1.6, 2.5, 12.0, (0.85, 1.0)),
        VehicleClass::Semi => (0.8, 2.0, 1.8, 3.0, 12.0, (0.85, 1.0)),
        VehicleClass::Pedestrian => (0.8, 1.5, 0.8, 0.6, 1.8, (0.75, 1.15)),
        VehicleClass::Cyclist => (1.0, 2.0, 1.2, 1.5, 6.0, (0.8, 1.1)),
    }
}

/// A road user on a lane.
#[derive(Debug, Clone)]
pub(crate) struct Agent {
    /// Lane index.
    pub lane: usize,
    /// Class.
    pub class: VehicleClass,
    /// Track id of each part (front to back).
    pub track_ids: Vec<u32>,
    /// Arc length of the front, metres.
    pub s_front_m: f64,
    /// Arc length of the front at the previous frame, metres.
    pub s_prev_frame_m: f64,
    /// Speed, m/s.
    pub v_mps: f64,
    /// Desired speed, m/s.
    v0_mps: f64,
    /// Total length, metres.
    length_m: f64,
}

/// Pose of one part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PartPose {
    /// Centre `[x, y]`, site frame.
    pub center_xy: [f64; 2],
    /// Heading, radians.
    pub yaw_rad: f64,
}

/// Signal state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Light {
    Green,
    Amber,
    Red,
}

fn light(sig: &SignalSpec, t_s: f64) -> Light {
    let phase = (t_s + sig.offset_s).rem_euclid(sig.cycle_s);
    if phase < sig.green_s {
        Light::Green
    } else if phase < sig.green_s + sig.amber_s {
        Light::Amber
    } else {
        Light::Red
    }
}

#[derive(Debug, Clone)]
struct Lane {
    path: Path,
    spec: LaneSpec,
    signal: Option<usize>,
    pending: u32,
    total_weight: f64,
}

/// All lanes and their agents.
#[derive(Debug, Clone)]
pub(crate) struct Traffic {
    lanes: Vec<Lane>,
    signals: Vec<SignalSpec>,
    /// Live agents, in spawn order.
    pub agents: Vec<Agent>,
    next_track_id: u32,
    /// Simulated time since the start of warm-up, seconds.
    pub t_s: f64,
    rng: ChaCha8Rng,
}

impl Traffic {
    /// Traffic of a (validated) scenario; track ids start at `first_track_id`.
    pub(crate) fn new(scenario: &Scenario, rng: ChaCha8Rng, first_track_id: u32) -> Self {
        let lanes = scenario
            .lanes
            .iter()
            .map(|l| Lane {
                path: Path::new(&l.points_m, l.turn_radius_m),
                signal: l
                    .signal
                    .as_ref()
                    .and_then(|n| scenario.signals.iter().position(|s| &s.name == n)),
                pending: 0,
                total_weight: l.mix.iter().map(|m| m.weight).sum(),
                spec: l.clone(),
            })
            .collect();
        Traffic {
            lanes,
            signals: scenario.signals.clone(),
            agents: Vec::new(),
            next_track_id: first_track_id,
            t_s: 0.0,
            rng,
        }
    }

    /// Advances by `dt_s` (a multiple of [`SUBSTEP_S`]) and records the previous-frame positions.
    pub(crate) fn advance(&mut self, dt_s: f64) {
        for a in &mut self.agents {
            a.s_prev_frame_m = a.s_front_m;
        }
        let steps = (dt_s / SUBSTEP_S).round().max(1.0) as usize;
        for _ in 0..steps {
            self.substep();
        }
    }

    fn substep(&mut self) {
        let dt = SUBSTEP_S;
        // Arrivals.
        for li in 0..self.lanes.len() {
            let rate = self.lanes[li].spec.spawn_per_min / 60.0;
            if self.rng.r#gen::<f64>() < rate * dt {
                self.lanes[li].pending = (self.lanes[li].pending + 1).min(4);
            }
            if self.lanes[li].pending > 0 {
                self.try_spawn(li);
            }
        }
        // Accelerations from the current state (synchronous update).
        let accels: Vec<f64> = (0..self.agents.len()).map(|i| self.accel_mps2(i)).collect();
        for (a, acc) in self.agents.iter_mut().zip(accels) {
            let v_new = (a.v_mps + acc * dt).max(0.0);
            a.s_front_m += 0.5 * (a.v_mps + v_new) * dt;
            a.v_mps = v_new;
        }
        let lanes = &self.lanes;
        self.agents
            .retain(|a| a.s_front_m - a.length_m < lanes[a.lane].path.length_m());
        self.t_s += dt;
    }

    /// The nearest agent ahead on the same lane: (gap to its rear, its speed).
    fn leader(&self, i: usize) -> Option<(f64, f64)> {
        let me = &self.agents[i];
        self.agents
            .iter()
            .enumerate()
            .filter(|&(j, o)| j != i && o.lane == me.lane && o.s_front_m > me.s_front_m)
            .map(|(_, o)| (o.s_front_m - o.length_m - me.s_front_m, o.v_mps))
            .min_by(|x, y| x.0.total_cmp(&y.0))
    }

    /// Footprints `(centre, yaw, half length, half width)` of every part of agent `j`.
    fn footprints(&self, j: usize) -> Vec<([f64; 2], f64, f64, f64)> {
        let a = &self.agents[j];
        parts(a.class)
            .iter()
            .map(|p| {
                let pose = self.part_pose(a.lane, a.s_front_m, p);
                (
                    pose.center_xy,
                    pose.yaw_rad,
                    0.5 * p.size_lwh_m[0],
                    0.5 * p.size_lwh_m[1],
                )
            })
            .collect()
    }

    /// Arc length (from agent `i`'s front) of the first point of its path ahead that lies in agent
    /// `j`'s footprint inflated by `i`'s half width, within `lookahead_m`.
    fn conflict_gap(&self, i: usize, j: usize, lookahead_m: f64) -> Option<f64> {
        let me = &self.agents[i];
        let path = &self.lanes[me.lane].path;
        let margin = 0.5 * parts(me.class)[0].size_lwh_m[1] + 0.3;
        let prints = self.footprints(j);
        let front = path.point_at(me.s_front_m);
        let reach = lookahead_m + self.agents[j].length_m + 2.0;
        if prints
            .iter()
            .all(|(c, ..)| (c[0] - front[0]).hypot(c[1] - front[1]) > reach)
        {
            return None;
        }
        let mut ds = 0.0;
        while ds <= lookahead_m {
            let p = path.point_at(me.s_front_m + ds);
            for (c, yaw, hl, hw) in &prints {
                let (sy, cy) = yaw.sin_cos();
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let lx = cy * dx + sy * dy;
                let ly = -sy * dx + cy * dy;
                if lx.abs() <= hl + 0.3 && ly.abs() <= hw + margin {
                    return Some(ds);
                }
            }
            ds += 0.75;
        }
        None
    }

    /// The nearest road user of another lane standing in this agent's path ahead (crossings,
    /// merges, shared approaches): `(gap, its speed along my heading)`. When two agents block each
    /// other, the one nearer the conflict goes first (ties: the lower track id), so none deadlock.
    fn path_obstacle(&self, i: usize) -> Option<(f64, f64)> {
        let me = &self.agents[i];
        let lookahead = (6.0 + 2.5 * me.v_mps).max(8.0);
        let my_yaw = self
            .part_pose(me.lane, me.s_front_m, &parts(me.class)[0])
            .yaw_rad;
        let mut best: Option<(f64, f64)> = None;
        for (j, other) in self.agents.iter().enumerate() {
            if j == i || other.lane == me.lane {
                continue;
            }
            let Some(gap) = self.conflict_gap(i, j, lookahead) else {
                continue;
            };
            let other_lookahead = (6.0 + 2.5 * other.v_mps).max(8.0);
            if let Some(other_gap) = self.conflict_gap(j, i, other_lookahead) {
                // Mutual conflict: the one nearer the conflict (already in it) goes first.
                let mine_first = gap < other_gap - 0.5
                    || ((gap - other_gap).abs() <= 0.5 && me.track_ids[0] < other.track_ids[0]);
                if mine_first {
                    continue;
                }
            }
            let other_yaw = self
                .part_pose(other.lane, other.s_front_m, &parts(other.class)[0])
                .yaw_rad;
            let v_along = (other.v_mps * (other_yaw - my_yaw).cos()).max(0.0);
            if best.is_none_or(|(g, _)| gap < g) {
                best = Some((gap, v_along));
            }
        }
        best
    }

    fn accel_mps2(&self, i: usize) -> f64 {
        let a = &self.agents[i];
        let lane = &self.lanes[a.lane];
        let (a_max, b, headway, s0, _, _) = driver(a.class);
        let s0 = lane.spec.standstill_gap_m.unwrap_or(s0);
        let v = a.v_mps;
        let v0 = a
            .v0_mps
            .min(lane.path.curve_speed_mps(a.s_front_m))
            .min(lane.path.curve_speed_mps(a.s_front_m + 8.0))
            .max(0.5);
        let mut obstacle = self.leader(i);
        let crossing = self.path_obstacle(i);
        if crossing.is_some_and(|(gap, _)| obstacle.is_none_or(|(g, _)| gap < g)) {
            obstacle = crossing;
        }
        if let (Some(sig), Some(stop)) = (lane.signal, lane.spec.stop_at_m) {
            let dist = stop - a.s_front_m;
            let state = light(&self.signals[sig], self.t_s);
            // Stop for red or amber unless too close to stop comfortably (then go through).
            let can_stop = dist > v * v / (2.0 * 1.5 * b) - 0.5;
            if dist > -0.5 && state != Light::Green && can_stop {
                let gap = (dist + s0 * 0.5).max(0.0);
                if obstacle.is_none_or(|(g, _)| gap < g) {
                    obstacle = Some((gap, 0.0));
                }
            }
        }
        let free = 1.0 - (v / v0).powi(4);
        let acc = match obstacle {
            Some((gap, v_lead)) => {
                let s_star =
                    s0 + (v * headway + v * (v - v_lead) / (2.0 * (a_max * b).sqrt())).max(0.0);
                a_max * (free - (s_star / gap.max(0.1)).powi(2))
            }
            None => a_max * free,
        };
        acc.clamp(-8.0, a_max)
    }

    fn try_spawn(&mut self, li: usize) {
        let lane = &self.lanes[li];
        // The last agent on the lane (smallest front position) must have cleared the entrance.
        let last = self
            .agents
            .iter()
            .filter(|a| a.lane == li)
            .min_by(|x, y| x.s_front_m.total_cmp(&y.s_front_m));
        let u: f64 = self.rng.r#gen::<f64>() * lane.total_weight;
        let mut acc = 0.0;
        let mut class = lane.spec.mix[lane.spec.mix.len() - 1].class;
        for m in &lane.spec.mix {
            acc += m.weight;
            if u < acc {
                class = m.class;
                break;
            }
        }
        let (_, _, _, s0, cap, (f_lo, f_hi)) = driver(class);
        let s0 = lane.spec.standstill_gap_m.unwrap_or(s0);
        let factor = f_lo + (f_hi - f_lo) * self.rng.r#gen::<f64>();
        let v0 = (lane.spec.speed_mps.min(cap) * factor).min(15.0);
        let start = lane.path.point_at(0.0);
        let length_new = parts(class)
            .iter()
            .map(|p| p.offset_m + p.size_lwh_m[0])
            .fold(0.0, f64::max);
        let blocked = (0..self.agents.len()).any(|j| {
            self.agents[j].lane != li
                && self.footprints(j).iter().any(|(c, _, hl, _)| {
                    (c[0] - start[0]).hypot(c[1] - start[1]) < hl + length_new + s0 + 2.0
                })
        });
        if blocked {
            return;
        }
        let mut v = v0;
        if let Some(l) = last {
            let rear = l.s_front_m - l.length_m;
            if rear < s0 + 2.0 {
                return; // entrance blocked; the arrival waits
            }
            if rear < 40.0 {
                v = v.min(l.v_mps);
            }
        }
        let ps = parts(class);
        let length = ps
            .iter()
            .map(|p| p.offset_m + p.size_lwh_m[0])
            .fold(0.0, f64::max);
        let track_ids = ps
            .iter()
            .map(|_| {
                let id = self.next_track_id;
                self.next_track_id += 1;
                id
            })
            .collect();
        self.lanes[li].pending -= 1;
        self.agents.push(Agent {
            lane: li,
            class,
            track_ids,
            s_front_m: 0.0,
            s_prev_frame_m: 0.0,
            v_mps: v,
            v0_mps: v0,
            length_m: length,
        });
    }

    /// Pose of a part whose front is at arc length `s_front` on `lane`: centre between the body's
    /// front and rear points on the path, heading along the chord.
    pub(crate) fn part_pose(&self, lane: usize, s_front: f64, part: &Part) -> PartPose {
        let path = &self.lanes[lane].path;
        let f = path.point_at(s_front - part.offset_m);
        let r = path.point_at(s_front - part.offset_m - part.size_lwh_m[0]);
        PartPose {
            center_xy: [0.5 * (f[0] + r[0]), 0.5 * (f[1] + r[1])],
            yaw_rad: (f[1] - r[1]).atan2(f[0] - r[0]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn rounded_corner_path_is_continuous_and_shorter_than_the_polyline() {
        let p = Path::new(&[[-50.0, 0.0], [0.0, 0.0], [0.0, 50.0]], 10.0);
        assert!(
            p.length_m() < 100.0 && p.length_m() > 90.0,
            "{}",
            p.length_m()
        );
        let mut prev = p.point_at(0.0);
        let mut s = 0.25;
        while s < p.length_m() {
            let q = p.point_at(s);
            let step = ((q[0] - prev[0]).powi(2) + (q[1] - prev[1]).powi(2)).sqrt();
            assert!(step <= 0.2501, "jump of {step} m at s = {s}");
            prev = q;
            s += 0.25;
        }
        // The arc keeps radius 10 about (-10, 10).
        let mid = p.point_at(p.length_m() / 2.0);
        let r = ((mid[0] + 10.0).powi(2) + (mid[1] - 10.0).powi(2)).sqrt();
        assert!((r - 10.0).abs() < 0.05, "{r}");
    }

    fn one_lane(stop: Option<f64>) -> Scenario {
        one_lane_with(stop, "")
    }

    /// One lane, stopped at a red light at `stop`, with `extra` lane keys (`key: value,`).
    fn one_lane_with(stop: Option<f64>, extra: &str) -> Scenario {
        let text = format!(
            r#"
name: t
sensors:
  - {{name: a, model: os1-64-1024, xyz_m: [0, 0, 6], rpy_deg: [0, 10, 0], topic: /a, frame_id: a}}
signals:
  - {{name: s, cycle_s: 1000, green_s: 0, amber_s: 0}}
lanes:
  - {{name: l, points_m: [[0, 0], [200, 0]], speed_mps: 13, {} {extra}
     spawn_per_min: 30, mix: [{{class: car, weight: 1}}, {{class: semi, weight: 1}}]}}
"#,
            stop.map(|s| format!("stop_at_m: {s}, signal: s,"))
                .unwrap_or_default()
        );
        Scenario::from_yaml(&text, "t").unwrap()
    }

    #[test]
    fn vehicles_queue_at_a_red_light_without_overlapping() {
        let mut t = Traffic::new(&one_lane(Some(100.0)), ChaCha8Rng::seed_from_u64(3), 1);
        t.advance(120.0);
        assert!(t.agents.len() >= 3, "queue of {}", t.agents.len());
        let mut fronts: Vec<(f64, f64, f64)> = t
            .agents
            .iter()
            .map(|a| (a.s_front_m, a.length_m, a.v_mps))
            .collect();
        fronts.sort_by(|a, b| b.0.total_cmp(&a.0));
        assert!(fronts[0].0 <= 100.5, "ran the red light: {}", fronts[0].0);
        assert!(
            fronts[0].2 < 0.2,
            "head of queue still moving at {}",
            fronts[0].2
        );
        for w in fronts.windows(2) {
            assert!(w[0].0 - w[0].1 > w[1].0, "overlap: {w:?}");
        }
    }

    /// Gaps between the stopped road users of a queue at a red light.
    fn queue_gaps(scenario: &Scenario) -> Vec<f64> {
        let mut t = Traffic::new(scenario, ChaCha8Rng::seed_from_u64(3), 1);
        t.advance(120.0);
        let mut fronts: Vec<(f64, f64)> = t
            .agents
            .iter()
            .filter(|a| a.v_mps < 0.05)
            .map(|a| (a.s_front_m, a.length_m))
            .collect();
        fronts.sort_by(|a, b| b.0.total_cmp(&a.0));
        fronts
            .windows(2)
            .map(|w| w[0].0 - w[0].1 - w[1].0)
            .collect()
    }

    #[test]
    fn a_lane_sets_the_gap_its_queue_stands_at() {
        let class_gaps = queue_gaps(&one_lane(Some(100.0)));
        let tight = queue_gaps(&one_lane_with(Some(100.0), "standstill_gap_m: 1.2,"));
        assert!(
            class_gaps.len() >= 3 && tight.len() >= 3,
            "{class_gaps:?} {tight:?}"
        );
        // Cars stand 2 m apart and semis 3 m by their drivers; the lane's 1.2 m overrides both.
        assert!(class_gaps.iter().all(|&g| g > 1.9), "{class_gaps:?}");
        assert!(tight.iter().all(|&g| (1.1..1.5).contains(&g)), "{tight:?}");
    }

    /// True when two yaw-rotated rectangles overlap (separating axis test).
    fn rects_overlap(a: ([f64; 2], f64, f64, f64), b: ([f64; 2], f64, f64, f64)) -> bool {
        let axes = [
            a.1,
            a.1 + std::f64::consts::FRAC_PI_2,
            b.1,
            b.1 + std::f64::consts::FRAC_PI_2,
        ];
        let radius = |r: ([f64; 2], f64, f64, f64), ax: [f64; 2]| {
            let (s, c) = r.1.sin_cos();
            r.2 * (c * ax[0] + s * ax[1]).abs() + r.3 * (-s * ax[0] + c * ax[1]).abs()
        };
        axes.iter().all(|&t| {
            let ax = [t.cos(), t.sin()];
            let d = ((a.0[0] - b.0[0]) * ax[0] + (a.0[1] - b.0[1]) * ax[1]).abs();
            d <= radius(a, ax) + radius(b, ax)
        })
    }

    #[test]
    fn road_users_of_crossing_lanes_never_overlap_in_shipped_scenarios() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
            .collect();
        files.sort();
        assert!(files.len() >= 5, "{files:?}");
        for file in files {
            let name = file.display().to_string();
            let scenario = Scenario::load(&name).unwrap();
            let mut t = Traffic::new(&scenario, ChaCha8Rng::seed_from_u64(11), 1);
            let mut worst = 0usize;
            let mut moving = 0usize;
            let steps = 400;
            for _ in 0..steps {
                t.advance(0.1);
                let prints: Vec<_> = (0..t.agents.len()).map(|j| t.footprints(j)).collect();
                let mut overlaps = 0;
                for a in 0..prints.len() {
                    for b in a + 1..prints.len() {
                        let hit = prints[a]
                            .iter()
                            .any(|&pa| prints[b].iter().any(|&pb| rects_overlap(pa, pb)));
                        overlaps += usize::from(hit);
                    }
                }
                worst = worst.max(overlaps);
                moving += t.agents.iter().filter(|a| a.v_mps > 1.0).count();
            }
            assert_eq!(worst, 0, "{name}: overlapping road users");
            // Traffic keeps flowing (no gridlock): on average several agents move.
            assert!(moving > steps * 5, "{name}: moving agent-frames: {moving}");
        }
    }

    #[test]
    fn free_flow_reaches_the_speed_limit_and_leaves_the_lane() {
        let mut t = Traffic::new(&one_lane(None), ChaCha8Rng::seed_from_u64(5), 1);
        t.advance(60.0);
        assert!(t.agents.iter().all(|a| a.v_mps <= 15.0));
        assert!(t.agents.iter().any(|a| a.v_mps > 9.0));
        assert!(t.next_track_id > 20, "agents spawned: {}", t.next_track_id);
        assert!(
            t.agents.len() < 20,
            "agents should leave the lane: {}",
            t.agents.len()
        );
    }
}
