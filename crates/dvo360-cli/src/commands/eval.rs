//! `dvo360 eval`: ATE and RPE of an estimated trajectory against ground truth.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use dvo360_core::eval::{Alignment, DEFAULT_MAX_DT, EvalOptions, Evaluation, Statistics, evaluate};
use dvo360_core::lie::so3;
use dvo360_core::trajectory::Trajectory;

/// Arguments of `dvo360 eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Ground-truth trajectory: TUM (`timestamp tx ty tz qx qy qz qw`), or EuRoC CSV if its name ends in
    /// `.csv`.
    gt: PathBuf,
    /// Estimated trajectory, in the same formats.
    est: PathBuf,
    /// How to align the estimate to the ground truth before measuring.
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Frame distance of the relative pose error, counted in associated poses.
    #[arg(long, default_value_t = 1, value_parser = parse_delta)]
    delta: usize,
    /// Largest timestamp difference of an associated pair, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = DEFAULT_MAX_DT)]
    max_dt: f64,
    /// Also write the results as JSON to OUT (`-`: to standard output, instead of the table).
    #[arg(long, value_name = "OUT")]
    json: Option<PathBuf>,
}

/// The alignments on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum AlignArg {
    /// Similarity: rotation, translation and scale (for monocular estimates).
    Sim3,
    /// Rigid: rotation and translation.
    Se3,
    /// No alignment.
    None,
}

impl From<AlignArg> for Alignment {
    fn from(arg: AlignArg) -> Self {
        match arg {
            AlignArg::Sim3 => Alignment::Sim3,
            AlignArg::Se3 => Alignment::Se3,
            AlignArg::None => Alignment::None,
        }
    }
}

/// Loads both trajectories, evaluates, prints the table and writes the JSON.
pub fn run(args: &EvalArgs) -> Result<ExitCode> {
    let gt = load(&args.gt)?;
    let est = load(&args.est)?;
    let options = EvalOptions {
        alignment: args.align.into(),
        delta: args.delta,
        max_dt: args.max_dt,
    };
    let evaluation = evaluate(&gt, &est, &options).with_context(|| {
        format!(
            "cannot evaluate {} against {}",
            args.est.display(),
            args.gt.display()
        )
    })?;
    if let Some(warning) = dvo360_app::outputs::partial_pairing_warning(&gt, &est, &evaluation) {
        eprintln!("dvo360: warning: {warning}");
    }
    let json = || serde_json::to_string_pretty(&evaluation).map(|text| text + "\n");
    match &args.json {
        Some(out) if out.as_os_str() == "-" => print!("{}", json().context("formatting the evaluation")?),
        Some(out) => {
            std::fs::write(out, json().context("formatting the evaluation")?)
                .with_context(|| format!("cannot write {}", out.display()))?;
            print_table(args, &evaluation);
        }
        None => print_table(args, &evaluation),
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_delta(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(delta) if delta >= 1 => Ok(delta),
        _ => Err("expected a whole number of frames, at least 1".to_owned()),
    }
}

/// A trajectory file: TUM, or EuRoC CSV for a `.csv` name ([`dvo360_app::outputs::load_trajectory`]).
pub fn load(path: &Path) -> Result<Trajectory> {
    dvo360_app::outputs::load_trajectory(path)
}

fn print_table(args: &EvalArgs, e: &Evaluation) {
    let t = &e.transform;
    let angle = so3::log(&t.rotation).norm().to_degrees();
    println!(
        "ground truth  {} ({} poses)",
        args.gt.display(),
        e.reference_poses
    );
    println!(
        "estimate      {} ({} poses)",
        args.est.display(),
        e.estimate_poses
    );
    println!(
        "associated    {} pairs, {:.1}% of the ground truth (max dt {} s)",
        e.matched,
        100.0 * e.coverage,
        e.options.max_dt
    );
    println!(
        "alignment     {}: scale {:.6}, rotation {:.4} deg, translation ({:.6}, {:.6}, {:.6})",
        e.options.alignment.name(),
        t.scale,
        angle,
        t.translation.x,
        t.translation.y,
        t.translation.z
    );
    println!(
        "RPE           delta {} (frames), {} pairs",
        e.options.delta, e.rpe_translation.count
    );
    println!();
    println!(
        "{:<11}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}",
        "", "rmse", "mean", "median", "std", "min", "max"
    );
    row("ATE [m]", &e.ate);
    row("RPE [m]", &e.rpe_translation);
    row("RPE [deg]", &e.rpe_rotation_deg);
}

fn row(label: &str, s: &Statistics) {
    println!(
        "{label:<11}{:>12.6}{:>12.6}{:>12.6}{:>12.6}{:>12.6}{:>12.6}",
        s.rmse, s.mean, s.median, s.std, s.min, s.max
    );
}
