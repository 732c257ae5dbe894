//! ROS 2 params files (`--params-file`) into typed, validated params: the pure-YAML loader lives in
//! [`rsu_pipeline::params`] (no DDS), so `rsu label` and the nodes read the same files the same
//! way; re-exported here under its old path.

pub use rsu_pipeline::params::file::*;
