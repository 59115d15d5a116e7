//! `dvo360`: monocular 360° visual odometry from the command line.

mod commands;
mod runtime;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Monocular 360° deep visual odometry for equirectangular video.
#[derive(Parser, Debug)]
#[command(name = "dvo360", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Track an equirectangular video, image folder or image list: a camera pose for every frame.
    Track(Box<commands::track::TrackArgs>),
    /// Track every input of a folder or manifest, each into a folder of its own, resumably, with a summary.
    Batch(Box<commands::batch::BatchArgs>),
    /// Report the runtime environment: versions, the ONNX Runtime library and whether it loads.
    Info(commands::info::InfoArgs),
    /// Render a synthetic 360° sequence with ground truth: frames, inverse-range maps, poses.
    Synth(commands::synth::SynthArgs),
    /// Compare an estimated trajectory with ground truth: ATE and RPE after Sim(3), SE(3) or no alignment.
    Eval(commands::eval::EvalArgs),
    /// Decode an input (video, image folder or .txt list) and report its frames: count, size, times.
    Frames(commands::frames::FramesArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Track(args) => commands::track::run(&args),
        Command::Batch(args) => commands::batch::run(&args),
        Command::Info(args) => commands::info::run(&args),
        Command::Synth(args) => commands::synth::run(&args),
        Command::Eval(args) => commands::eval::run(&args),
        Command::Frames(args) => commands::frames::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
