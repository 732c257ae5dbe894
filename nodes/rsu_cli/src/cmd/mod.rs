//! One module per subcommand.

pub mod demo;
pub mod eval;
pub mod import;
pub mod inspect;
pub mod label;
pub mod play;
pub mod render;
pub mod simulate;
pub mod topics;
