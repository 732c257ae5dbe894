//! Rigid transforms between named frames, and a static transform tree (as /tf_static describes one).
//!
//! Naming follows the frames a transform maps: `site_from_lidar` maps points in the `lidar` frame to
//! the `site` frame, `p_site = site_from_lidar * p_lidar`.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// Errors resolving frames in a [`TfTree`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TfError {
    /// A frame appears nowhere in the tree.
    #[error("frame `{0}` is not in the transform tree (known frames: {1})")]
    UnknownFrame(String, String),
    /// Two frames are in disconnected trees.
    #[error("frames `{0}` and `{1}` are not connected by the transform tree")]
    NotConnected(String, String),
    /// A child was given two different parents.
    #[error("frame `{child}` has two parents: `{first}` and `{second}`")]
    TwoParents {
        /// The child frame.
        child: String,
        /// The parent seen first.
        first: String,
        /// The conflicting parent.
        second: String,
    },
    /// The tree has no single root.
    #[error("the transform tree has {0} roots ({1}); name the fixed frame explicitly")]
    NoSingleRoot(usize, String),
    /// Following parents loops.
    #[error("the transform tree has a cycle through `{0}`")]
    Cycle(String),
    /// A transform contains NaN/inf or a zero quaternion.
    #[error("transform `{parent}` -> `{child}` is not a finite rigid transform")]
    NotFinite {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
    },
}

/// Builds an isometry from a translation and a `[x, y, z, w]` quaternion (ROS order), normalising the
/// quaternion. `None` if any value is not finite or the quaternion is zero.
pub fn isometry_from_ros(t: [f64; 3], q_xyzw: [f64; 4]) -> Option<Isometry3<f64>> {
    if t.iter().chain(q_xyzw.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]);
    if q.norm() < 1e-9 {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// An isometry from a translation and roll/pitch/yaw (radians, applied as R = Rz(yaw) Ry(pitch) Rx(roll)).
pub fn isometry_from_xyz_rpy(t: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Transforms points in place by `dst_from_src` (single precision output, double precision math).
pub fn transform_points(dst_from_src: &Isometry3<f64>, points: &mut [[f32; 3]]) {
    let m = dst_from_src.to_homogeneous().cast::<f32>();
    for p in points.iter_mut() {
        let v = Vector3::new(p[0], p[1], p[2]);
        let r = m.fixed_view::<3, 3>(0, 0) * v + m.fixed_view::<3, 1>(0, 3);
        *p = [r.x, r.y, r.z];
    }
}

/// A static transform tree: each child has one parent and one `parent_from_child` transform.
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    /// child -> (parent, parent_from_child)
    edges: BTreeMap<String, (String, Isometry3<f64>)>,
}

impl TfTree {
    /// An empty tree.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `parent_from_child`. Re-adding the same edge replaces the transform (latched /tf_static
    /// republishes); a different parent for a known child is an error.
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        parent_from_child: Isometry3<f64>,
    ) -> Result<(), TfError> {
        let finite = parent_from_child
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
            && parent_from_child
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite());
        if !finite {
            return Err(TfError::NotFinite {
                parent: parent.into(),
                child: child.into(),
            });
        }
        if let Some((p, _)) = self.edges.get(child)
            && p != parent
        {
            return Err(TfError::TwoParents {
                child: child.into(),
                first: p.clone(),
                second: parent.into(),
            });
        }
        self.edges
            .insert(child.into(), (parent.into(), parent_from_child));
        Ok(())
    }

    /// Every frame named in the tree, sorted.
    pub fn frames(&self) -> BTreeSet<String> {
        let mut s: BTreeSet<String> = self.edges.keys().cloned().collect();
        s.extend(self.edges.values().map(|(p, _)| p.clone()));
        s
    }

    /// True when no transform has been added.
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// The frames that have no parent, sorted.
    pub fn roots(&self) -> Vec<String> {
        self.frames()
            .into_iter()
            .filter(|f| !self.edges.contains_key(f))
            .collect()
    }

    /// The single root of the tree (the default fixed frame).
    pub fn root(&self) -> Result<String, TfError> {
        // A loop of parents leaves its frames without a root: name the loop, not the count.
        for f in self.edges.keys() {
            self.to_root(f)?;
        }
        let roots = self.roots();
        match roots.as_slice() {
            [r] => Ok(r.clone()),
            _ => Err(TfError::NoSingleRoot(roots.len(), roots.join(", "))),
        }
    }

    /// `root_from_frame` and the root reached, following parents.
    fn to_root(&self, frame: &str) -> Result<(String, Isometry3<f64>), TfError> {
        let mut acc = Isometry3::identity();
        let mut cur = frame.to_string();
        let mut steps = 0;
        while let Some((parent, pfc)) = self.edges.get(&cur) {
            acc = pfc * acc;
            cur = parent.clone();
            steps += 1;
            if steps > self.edges.len() {
                return Err(TfError::Cycle(frame.into()));
            }
        }
        Ok((cur, acc))
    }

    /// `target_from_source`, resolving chains through common ancestors.
    pub fn lookup(&self, target: &str, source: &str) -> Result<Isometry3<f64>, TfError> {
        let frames = self.frames();
        for f in [target, source] {
            if !frames.contains(f) {
                return Err(TfError::UnknownFrame(
                    f.into(),
                    frames.iter().cloned().collect::<Vec<_>>().join(", "),
                ));
            }
        }
        let (rt, root_from_target) = self.to_root(target)?;
        let (rs, root_from_source) = self.to_root(source)?;
        if rt != rs {
            return Err(TfError::NotConnected(target.into(), source.into()));
        }
        Ok(root_from_target.inverse() * root_from_source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree() -> TfTree {
        let mut t = TfTree::new();
        t.insert(
            "site",
            "pole_a",
            isometry_from_xyz_rpy([10.0, 0.0, 6.0], [0.0, 0.0, 1.0]),
        )
        .unwrap();
        t.insert(
            "pole_a",
            "lidar_a",
            isometry_from_xyz_rpy([0.0, 0.5, 0.2], [0.0, 0.3, 0.0]),
        )
        .unwrap();
        t.insert(
            "site",
            "lidar_b",
            isometry_from_xyz_rpy([-10.0, 0.0, 6.0], [0.1, 0.2, 3.0]),
        )
        .unwrap();
        t
    }

    #[test]
    fn resolves_chains_to_the_root() {
        let t = tree();
        assert_eq!(t.root().unwrap(), "site");
        let a = t.lookup("site", "lidar_a").unwrap();
        let expect = isometry_from_xyz_rpy([10.0, 0.0, 6.0], [0.0, 0.0, 1.0])
            * isometry_from_xyz_rpy([0.0, 0.5, 0.2], [0.0, 0.3, 0.0]);
        assert!((a.to_homogeneous() - expect.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn lookup_between_siblings_goes_through_the_common_ancestor() {
        let t = tree();
        let b_from_a = t.lookup("lidar_b", "lidar_a").unwrap();
        let direct =
            t.lookup("site", "lidar_b").unwrap().inverse() * t.lookup("site", "lidar_a").unwrap();
        assert!((b_from_a.to_homogeneous() - direct.to_homogeneous()).norm() < 1e-12);
        let back = t.lookup("lidar_a", "lidar_b").unwrap() * b_from_a;
        assert!(
            (back.to_homogeneous() - Isometry3::<f64>::identity().to_homogeneous()).norm() < 1e-12
        );
    }

    #[test]
    fn errors_name_the_unknown_frame_and_conflicting_parent() {
        let mut t = tree();
        let e = t.lookup("site", "lidar_x").unwrap_err();
        assert!(e.to_string().contains("lidar_x"), "{e}");
        let e = t
            .insert("other", "lidar_b", Isometry3::identity())
            .unwrap_err();
        assert!(matches!(e, TfError::TwoParents { .. }), "{e}");
        t.insert("elsewhere", "gps", Isometry3::identity()).unwrap();
        assert!(matches!(t.root(), Err(TfError::NoSingleRoot(2, _))));
        assert!(matches!(
            t.lookup("site", "gps"),
            Err(TfError::NotConnected(..))
        ));
    }

    #[test]
    fn rejects_non_finite_and_zero_quaternions() {
        assert!(isometry_from_ros([0.0, f64::NAN, 0.0], [0.0, 0.0, 0.0, 1.0]).is_none());
        assert!(isometry_from_ros([0.0; 3], [0.0; 4]).is_none());
        let iso = isometry_from_ros([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 2.0]).unwrap();
        assert!((iso.rotation.angle()).abs() < 1e-12, "normalised");
    }

    #[test]
    fn transform_points_applies_rotation_then_translation() {
        let iso = isometry_from_xyz_rpy([1.0, 0.0, 0.0], [0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let mut p = [[1.0_f32, 0.0, 0.0]];
        transform_points(&iso, &mut p);
        assert!(
            (p[0][0] - 1.0).abs() < 1e-6 && (p[0][1] - 1.0).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn a_cycle_is_named_as_a_cycle_not_as_zero_roots() {
        let mut tf = TfTree::new();
        tf.insert("a", "b", Isometry3::identity()).unwrap();
        tf.insert("b", "c", Isometry3::identity()).unwrap();
        tf.insert("c", "a", Isometry3::identity()).unwrap();
        let err = tf.root().unwrap_err();
        assert!(matches!(err, TfError::Cycle(_)), "{err}");
        assert!(err.to_string().contains("cycle"), "{err}");
    }
}
