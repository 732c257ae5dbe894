//! One module per subcommand.

pub mod demo;
pub mod detector;
pub mod eval;
pub mod import;
pub mod infer;
pub mod inspect;
pub mod label;
pub mod play;
pub mod render;
pub mod simulate;
pub mod topics;
pub mod train;
