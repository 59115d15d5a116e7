//! `dvo360 batch`: every input of a folder or manifest tracked into a folder of its own, resumably, with a
//! summary table.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use dvo360_app::batch::{self, BatchOptions, ItemRecord, Status, Summary};

use super::track::{MaxSize, TrackerArgs, parse_max_size};

/// Exit code when every item ran but some failed or broke off; their errors are in the summary.
pub const EXIT_ITEMS_FAILED: u8 = 4;

/// Arguments of `dvo360 batch`.
#[derive(Args, Debug)]
pub struct BatchArgs {
    /// A folder of inputs (videos, image folders, `.txt` image lists, rendered sequences) or a manifest
    /// (`.csv` with a `path` column, or `.jsonl`; optional `name`, `gt`, `config`, `set`, `size`, `fps`).
    inputs: PathBuf,
    /// The output folder: a folder per item, `summary.csv` and `summary.json`.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Items tracked at the same time; the cores are shared evenly between them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
    jobs: u16,
    /// Run the items that failed or broke off in an earlier run again (completed items are always skipped).
    #[arg(long)]
    retry_failed: bool,
    // The model, the backends, and the configuration of every item without its own.
    #[command(flatten)]
    setup: TrackerArgs,
    /// Largest working size of an item without `size`; `none` keeps the reference's size.
    #[arg(long, value_name = "WxH|none", default_value = "1024x512", value_parser = parse_max_size)]
    max_size: MaxSize,
    /// Frame rate for inputs without timestamps.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// onnxruntime threads per item (0: the cores divided by --jobs).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// No line per finished item.
    #[arg(long)]
    quiet: bool,
}

/// Runs the batch and prints a line per finished item and the counts.
pub fn run(args: &BatchArgs) -> Result<ExitCode> {
    let items = batch::plan(&args.inputs)?;
    // The configuration of the batch is checked before the first item, so that a typo does not fail them all.
    batch::load_config(&args.setup.config, &args.setup.overrides())?;
    let roots = dvo360_onnx::locate::search_roots();
    let model = args.setup.model_dir(&roots)?;
    let backend = args.setup.backend()?;
    let jobs = usize::from(args.jobs);
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let threads = if args.threads > 0 {
        args.threads
    } else {
        batch::threads_per_job(cores, jobs)
    };
    let options = BatchOptions {
        model,
        roots,
        config: args.setup.config.clone(),
        set: args.setup.overrides(),
        max_size: args.max_size.0,
        provider: args.setup.provider,
        backend,
        threads,
        fps: args.fps,
        read_ahead: dvo360_app::outputs::DEFAULT_READ_AHEAD,
        loop_store: args.setup.loop_store.clone(),
    };
    let pending = items
        .iter()
        .filter(|item| batch::needs_run(&args.out, item, args.retry_failed))
        .count();
    if !args.quiet {
        eprintln!(
            "dvo360: batch of {} items, {} to run ({} skipped as done), {jobs} at a time with {threads} threads each",
            items.len(),
            pending,
            items.len() - pending
        );
    }
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = Arc::clone(&interrupted);
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let done = AtomicUsize::new(0);
    let started = Instant::now();
    let summary = batch::run_local(
        &items,
        &args.out,
        &options,
        jobs,
        args.retry_failed,
        &interrupted,
        |record| {
            let k = done.fetch_add(1, Ordering::SeqCst) + 1;
            if !args.quiet {
                eprintln!("dvo360: [{k}/{pending}] {}", item_line(record));
            }
        },
    )?;
    report(args, &summary, started.elapsed().as_secs_f64());
    let c = summary.counts;
    Ok(if interrupted.load(Ordering::SeqCst) || c.pending > 0 {
        ExitCode::from(super::track::EXIT_INTERRUPTED)
    } else if c.failed + c.partial > 0 {
        ExitCode::from(EXIT_ITEMS_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}

/// One line for a finished item.
fn item_line(r: &ItemRecord) -> String {
    let mut line = format!("{} {}", r.name, r.status.name());
    if r.frames > 0 {
        line += &format!(", {} frames at {:.1} frames/s", r.frames, r.frames_per_second);
    }
    if r.lost_frames > 0 {
        line += &format!(", {} lost in {} spans", r.lost_frames, r.lost_spans.len());
    }
    if let Some(ate) = r.ate_percent {
        line += &format!(", ATE {ate:.2} % of the path");
    }
    if let Some(error) = &r.error {
        line += &format!(": {error}");
    }
    line
}

fn report(args: &BatchArgs, summary: &Summary, seconds: f64) {
    let c = summary.counts;
    println!(
        "batch: {} completed, {} partial, {} failed, {} pending in {seconds:.1} s; summary: {}",
        c.completed,
        c.partial,
        c.failed,
        c.pending,
        args.out.join(batch::SUMMARY_CSV).display()
    );
    for r in summary
        .items
        .iter()
        .filter(|r| matches!(r.status, Status::Failed | Status::Partial))
    {
        println!("  {}", item_line(r));
    }
}
