//! rsu_perception: every algorithm of rsu-autolabel, free of ROS, DDS and wall clocks.
//!
//! Time is always an argument (`stamp_ns: i64`, from `header.stamp`); clouds arrive already decoded
//! into the structure-of-arrays [`cloud::Cloud`].

pub mod boxfit;
pub mod cloud;
pub mod cluster;
pub mod dataset;
pub mod discovery;
pub mod eval;
pub mod export;
pub mod flow;
pub mod geom;
pub mod ground;
pub mod io;
pub mod labels;
pub mod openlabel;
pub mod params;
pub mod refine;
pub mod render;
pub mod sim;
pub mod sim_pipeline;
pub mod stats;
pub mod sync;
pub mod track;
pub mod transform;
