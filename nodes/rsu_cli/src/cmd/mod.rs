//! One module per subcommand.

pub mod chart;
pub mod demo;
pub mod detector;
pub mod eval;
pub mod fine_tune;
pub mod import;
pub mod infer;
pub mod inspect;
pub mod label;
pub mod play;
pub mod render;
pub mod self_train;
pub mod simulate;
pub mod topics;
pub mod train;

/// A progress bar drawn with `template` (indicatif's syntax) over `len` steps; hidden when `quiet`.
pub fn progress_bar(quiet: bool, len: u64, template: &str) -> indicatif::ProgressBar {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(len)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}
