//! `rsu`: the CLI of rsu-autolabel (simulate, import, label, eval, train, infer, render, demo, and the bag player `play`).
//!
//! Each subcommand lives in `cmd/<name>.rs` as an `Args` struct (clap) and a `run(args)` function,
//! so tests and other commands (`demo`) can call them directly.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rsu_node::RosArgs;

mod cmd;

/// Offline tools of rsu-autolabel: auto-labeling of vehicles in roadside-unit LiDAR.
#[derive(Debug, Parser)]
#[command(name = "rsu", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the PointCloud2 layout and point statistics of validation files (PCD, KITTI .bin).
    Inspect(cmd::inspect::Args),
    /// Simulate RSU LiDARs at an intersection: writes DIR/bag, DIR/gt.json, DIR/site.yaml.
    Simulate(cmd::simulate::Args),
    /// nuScenes detection metrics and IoU-0.3 recall of predictions against ground truth.
    Eval(cmd::eval::Args),
    /// Discover and label vehicles in a rosbag2 bag: writes DIR/labels.json (nuScenes format).
    ///
    /// Exit status: 0 when the whole bag was labeled, 3 when the bag is damaged and the labels
    /// cover the frames before the damage (labels.json is written, with `meta.bag_error`), 1 on
    /// an error (nothing written).
    Label(cmd::label::Args),
    /// A public dataset (TUMTraf) into a bag with /tf_static and gt.json in the site frame: writes
    /// DIR/bag and DIR/gt.json.
    ///
    /// Exit status: 0 when every point cloud was imported, 3 when some could not be read (they are
    /// named in the log and left out with their ground truth), 1 on an error.
    Import(cmd::import::Args),
    /// Train the BEV vehicle detector on bags and their labels (from `rsu label`): writes a
    /// checkpoint directory (model.safetensors, optimizer.bpk, checkpoint.json, loss.png);
    /// resumes one.
    Train(cmd::train::Args),
    /// Run a detector checkpoint on a bag: writes DIR/labels.json (the format `rsu label` writes).
    ///
    /// Exit status: 0 when the whole bag was read, 3 when the bag is damaged and the labels cover
    /// the frames before the damage, 1 on an error.
    Infer(cmd::infer::Args),
    /// Self-training rounds: train on discovered labels, pseudo-label the bags with the detector
    /// (score filter, tracking, offline refinement), retrain; evaluates each round and writes
    /// the rounds table (rounds.md, rounds.json, rounds.png).
    ///
    /// Exit status: 0 when every bag was read to its end, 3 when one is damaged (its frames
    /// before the damage were used), 1 on an error.
    SelfTrain(cmd::self_train::Args),
    /// Fine-tune a detector on a few manually labeled frames (chosen least-confident first or
    /// at random), alone or mixed with the other frames' pseudo-labels: writes the selection
    /// and a checkpoint.
    FineTune(cmd::fine_tune::Args),
    /// The main job on the embedded default: simulate, label with every method, evaluate, print the table.
    Demo(cmd::demo::Args),
    /// Bird's-eye PNG of one frame of a bag with GT and predicted boxes.
    Render(cmd::render::Args),
    /// The topics of a bag (or, with --sensors, the sensor topics `rsu label` labels).
    Topics(cmd::topics::Args),
    /// Play a rosbag2 bag onto DDS as the node /rsu/play: original timing, /tf_static latched,
    /// /clock, and a latched rsu_msgs/StreamEnd at the end.
    ///
    /// Accepts a trailing `--ros-args ... [--]` block. Exit status: 0 when the bag was played to
    /// its end (or a signal stopped it), 3 when part of it could not be played (damaged bag; the
    /// end message carries the counts actually published), 1 on an error.
    Play(cmd::play::Args),
}

/// Exit status of a run that wrote its outputs from part of its input only (e.g. `rsu label` on
/// a damaged bag: labels for the frames before the damage). 0 is a complete run, 1 an error.
pub const EXIT_PARTIAL: u8 = 3;

fn main() -> anyhow::Result<ExitCode> {
    // `ros2 run` / `ros2 launch` append a `--ros-args` block, which clap must not see.
    let (argv, ros_args) = RosArgs::split(std::env::args_os());
    rsu_node::init_logging_with_ros_args(&ros_args); // --log-level
    let cli = Cli::parse_from(argv);
    if !matches!(cli.command, Command::Play(_)) && ros_args != RosArgs::default() {
        anyhow::bail!("--ros-args is only accepted by `rsu play`");
    }
    let complete = match cli.command {
        Command::Inspect(args) => cmd::inspect::run(args).map(|()| true),
        Command::Simulate(args) => cmd::simulate::run(args).map(|_| true),
        Command::Eval(args) => cmd::eval::run(args).map(|()| true),
        Command::Label(args) => cmd::label::run(args).map(|s| s.complete()),
        Command::Import(args) => cmd::import::run(args).map(|s| s.complete()),
        Command::Train(args) => cmd::train::run(args).map(|_| true),
        Command::Infer(args) => cmd::infer::run(args).map(|s| s.complete()),
        Command::FineTune(args) => cmd::fine_tune::run(args).map(|()| true),
        Command::SelfTrain(args) => cmd::self_train::run(args).map(|s| s.complete),
        Command::Demo(args) => cmd::demo::run(args).map(|_| true),
        Command::Render(args) => cmd::render::run(args).map(|()| true),
        Command::Topics(args) => cmd::topics::run(args).map(|()| true),
        Command::Play(args) => cmd::play::run(args, &ros_args).map(|o| o.complete()),
    }?;
    Ok(if complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_PARTIAL)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_subcommand_s_arguments_are_well_formed() {
        // clap's own consistency checks (duplicate ids or flags, bad `requires`), which a
        // release build does not run.
        <Cli as clap::CommandFactory>::command().debug_assert();
    }
}
