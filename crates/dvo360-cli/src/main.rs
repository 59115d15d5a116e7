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
    /// Report the runtime environment: versions, the ONNX Runtime library and whether it loads.
    Info(commands::info::InfoArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => commands::info::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
