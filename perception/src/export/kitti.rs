//! KITTI object-layout conventions without a camera (`DIR/kitti/`, written by
//! [`super::frames::FrameExport`] with [`super::frames::Layout::Kitti`]).
//!
//! An RSU has no camera, so the "camera" is the LiDAR (site) frame turned into KITTI's rectified
//! camera axes (x right, y down, z forward), exactly as OpenPCDet's own camera-free conversion
//! (`kitti_utils.transform_annotations_to_kitti_format`) does it:
//!
//! - `velodyne/<id>.bin`: float32 little endian, rows of x, y, z, intensity in the **site frame**
//!   (the aggregated cloud of every sensor, z up); intensity is the sensor's raw value (not
//!   rescaled to KITTI's 0..1 reflectance; divide by the sensor's full scale, e.g. 255 or 65535 for
//!   an Ouster, if a model expects it).
//! - `calib/<id>.txt`: the seven lines in KITTI's order (OpenPCDet reads them by position):
//!   `P0`..`P3` = `[I | 0]`, `R0_rect` = I, `Tr_velo_to_cam` = `[[0,-1,0,0],[0,0,-1,0],[1,0,0,0]]`
//!   (x_cam = -y, y_cam = -z, z_cam = x), `Tr_imu_to_velo` = `[I | 0]`.
//! - `label_2/<id>.txt`: `type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y`
//!   (15 fields, the ground-truth form: the labels' scores stay in `labels.json`):
//!   - `type`: `Car` for every wheeled vehicle (the project's merged `car`), `Pedestrian`,
//!     `Cyclist` for a bicycle, other names capitalised;
//!   - `truncated` 0.00, `occluded` 0: nothing is cut by an image border;
//!   - `bbox` `0.00 0.00 50.00 50.00`: KITTI's evaluation ignores ground truth whose 2D box is
//!     lower than 25-40 px, so an empty box would hide every object; OpenPCDet uses this box;
//!   - `h w l`: height, width, length in metres;
//!   - `x y z`: the **bottom** centre in camera axes: `(-y_site, -(z_site - h/2), x_site)`;
//!   - `rotation_y` = `-yaw - pi/2` and `alpha` = `-atan2(-y_site, x_site) + rotation_y`, both
//!     wrapped to [-pi, pi] (OpenPCDet's formulas).
//!
//! What the layout cannot hold: velocity, track id, score and attribute (all in `labels.json`),
//! roll and pitch (none: our boxes are upright). OpenPCDet's `KittiDataset` itself also wants
//! `image_2/` and crops to the camera's field of view; use `--format openpcdet` for OpenPCDet and
//! this layout for KITTI-reading tools.

use std::f64::consts::{FRAC_PI_2, PI};

use crate::labels::{DetectionBox, VEHICLE};

/// The calibration file of every frame.
pub const CALIB: &str = "P0: 1 0 0 0 0 1 0 0 0 0 1 0
P1: 1 0 0 0 0 1 0 0 0 0 1 0
P2: 1 0 0 0 0 1 0 0 0 0 1 0
P3: 1 0 0 0 0 1 0 0 0 0 1 0
R0_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0
Tr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0
";

/// The KITTI `type` of one of our detection names.
pub fn class_name(detection_name: &str) -> String {
    match detection_name {
        VEHICLE => "Car".into(),
        "pedestrian" => "Pedestrian".into(),
        "bicycle" => "Cyclist".into(),
        other => super::frames::class_name(other),
    }
}

fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// One label line (no trailing newline).
pub fn label_line(b: &DetectionBox) -> String {
    let [w, l, h] = b.size;
    let [x, y, z] = b.translation;
    let ry = wrap_pi(-b.yaw() - FRAC_PI_2);
    let alpha = wrap_pi(-(-y).atan2(x) + ry);
    let (xc, yc, zc) = (-y, -(z - h / 2.0), x);
    format!(
        "{} 0.00 0 {alpha:.6} 0.00 0.00 50.00 50.00 {h:.4} {w:.4} {l:.4} {xc:.4} {yc:.4} {zc:.4} {ry:.6}",
        class_name(&b.detection_name)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A label line read back as OpenPCDet does (`object3d_kitti.Object3d` then
    /// `box_utils.boxes3d_kitti_camera_to_lidar` through the calibration's matrices):
    /// `(x, y, z centre, l, w, h, heading)` in the LiDAR frame.
    fn read_back(line: &str, calib: &str) -> [f64; 7] {
        let f: Vec<&str> = line.split(' ').collect();
        assert_eq!(f.len(), 15, "{line}");
        let v = |i: usize| f[i].parse::<f64>().unwrap();
        let (h, w, l) = (v(8), v(9), v(10));
        let loc = [v(11), v(12), v(13)];
        let ry = v(14);
        // Calibration by line position: line 4 is R0 (3x3), line 5 Tr_velo_to_cam (3x4).
        let lines: Vec<Vec<f64>> = calib
            .lines()
            .map(|l| {
                l.split_whitespace()
                    .skip(1)
                    .map(|x| x.parse().unwrap())
                    .collect()
            })
            .collect();
        let (r0, v2c) = (&lines[4], &lines[5]);
        // rect -> lidar: invert R0 * [V2C; 0 0 0 1] (both orthonormal here, no translation).
        let m =
            |r: usize, c: usize| -> f64 { (0..3).map(|k| r0[r * 3 + k] * v2c[k * 4 + c]).sum() };
        let mut p = [0.0; 3];
        for (c, pc) in p.iter_mut().enumerate() {
            *pc = (0..3).map(|r| m(r, c) * loc[r]).sum();
        }
        [p[0], p[1], p[2] + h / 2.0, l, w, h, -(ry + FRAC_PI_2)]
    }

    fn car(x: f64, y: f64, yaw: f64) -> DetectionBox {
        DetectionBox {
            sample_token: "1".into(),
            translation: [x, y, 0.8],
            size: [1.9, 4.6, 1.6],
            rotation: DetectionBox::rotation_from_yaw(yaw),
            velocity: [0.0; 2],
            detection_name: VEHICLE.into(),
            detection_score: 0.7,
            attribute_name: String::new(),
            track_id: None,
            num_pts: None,
            category: None,
            heading_source: None,
        }
    }

    #[test]
    fn label_lines_read_back_through_the_calibration_as_the_same_box() {
        for (x, y, yaw) in [(12.0, -3.0, 0.3), (-20.5, 7.25, 2.9), (0.5, 30.0, -1.7)] {
            let b = car(x, y, yaw);
            let line = label_line(&b);
            let [bx, by, bz, l, w, h, heading] = read_back(&line, CALIB);
            assert!((bx - x).abs() < 1e-4 && (by - y).abs() < 1e-4, "{line}");
            assert!((bz - 0.8).abs() < 1e-4, "{line}");
            assert_eq!((l, w, h), (4.6, 1.9, 1.6));
            assert!(
                wrap_pi(heading - yaw).abs() < 1e-5,
                "{line}: {heading} vs {yaw}"
            );
            let ry: f64 = line.split(' ').nth(14).unwrap().parse().unwrap();
            assert!((-PI..=PI).contains(&ry));
        }
        assert!(label_line(&car(1.0, 1.0, 0.0)).starts_with("Car 0.00 0 "));
        assert!(label_line(&car(1.0, 1.0, 0.0)).contains(" 0.00 0.00 50.00 50.00 "));
    }

    #[test]
    fn alpha_is_the_observation_angle() {
        // A car straight ahead (+x) heading along +x: ry = -pi/2, and it is seen head-on, so
        // alpha = ry - 0 ... -atan2(-0, x) = 0 -> alpha = ry.
        let line = label_line(&car(10.0, 0.0, 0.0));
        let f: Vec<f64> = line
            .split(' ')
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        assert!((f[2] - (-FRAC_PI_2)).abs() < 1e-6, "{line}");
        assert!((f[13] - (-FRAC_PI_2)).abs() < 1e-6, "{line}");
        assert_eq!(CALIB.lines().count(), 7);
    }
}
