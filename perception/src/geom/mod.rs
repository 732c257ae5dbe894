//! Box and pose geometry shared by evaluation, tracking, discovery and refinement: yaw-rotated boxes
//! with their BEV / 3D IoU ([`iou`]) and GIoU ([`giou`]), rigid BEV poses ([`pose`]), heading angle
//! helpers ([`angle`]) and the optimal assignment solver ([`assign`]).
//!
//! A base module: it uses nothing of the crate but [`crate::labels`], so `eval` and `track` can both
//! build on it without depending on each other.

pub mod angle;
pub mod assign;
pub mod giou;
pub mod iou;
pub mod pose;
