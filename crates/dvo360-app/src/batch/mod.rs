//! A collection of inputs tracked item by item (`dvo360 batch`, and each task of `dvo360_rs.batch`).
//!
//! - [`plan`]: the items of a folder or a manifest ([`Item`], with ground truth and settings of its own).
//! - [`run_item`]: one item tracked into its folder, `<out>/<name>/` (`trajectory.tum`, `stats.json`,
//!   `plot.png`, `points.ply`, `frames.csv`), then its record `item.json`, written last and atomically. It
//!   never fails: whatever goes wrong (panics included) is the record's error.
//! - [`run_local`]: the items that need it ([`needs_run`]: no record, or a failed one with `retry_failed`),
//!   `jobs` at a time on this machine.
//! - [`Summary`]: every item's record in one table, `summary.csv` and `summary.json`.
//!
//! Items are independent, so the order in which they finish does not change any item's result.

mod plan;
mod record;

pub use plan::{Item, ItemSettings, VIDEO_EXTENSIONS, plan, read_manifest, sanitise, scan_folder};
pub use record::{
    Counts, ItemRecord, LostSpan, RECORD_FILE, SUMMARY_CSV, SUMMARY_JSON, Status, Summary, item_dir,
    needs_run, read_record, write_atomic, write_record,
};

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use dvo360_core::track::{HealthState, TrackConfig};
use dvo360_io::{Size, SourceOptions, WorkingSize};
use dvo360_onnx::ExecutionProvider;

use crate::outputs::{
    Ending, Evaluated, Outputs, Tracked, ate_percent, load_trajectory, open_source, path_length, track_source,
};
use crate::{AnyTracker, Backend, Run, RunStats};

/// How every item of a batch is tracked, unless its own settings say otherwise.
#[derive(Clone, Debug)]
pub struct BatchOptions {
    /// The model folder.
    pub model: PathBuf,
    /// Where the onnxruntime library is searched from.
    pub roots: Vec<PathBuf>,
    /// A configuration preset or TOML file.
    pub config: String,
    /// `FIELD=VALUE` overrides of the configuration.
    pub set: Vec<String>,
    /// The largest working size (`None`: the reference's size).
    pub max_size: Option<Size>,
    /// Where the networks run.
    pub provider: ExecutionProvider,
    /// Where the bundle adjustment runs.
    pub backend: Backend,
    /// onnxruntime threads per item (0: one per core).
    pub threads: usize,
    /// The frame rate of inputs without timestamps.
    pub fps: f64,
    /// Frames decoded ahead of the tracker ([`track_source`]).
    pub read_ahead: usize,
    /// Where loop closure keeps remembered features (`None`: a file in the temporary folder if one can be
    /// made there, else memory; [`crate::loop_store::LoopStore::apply_chosen`]).
    pub loop_store: Option<crate::loop_store::LoopStore>,
}

/// The threads each of `jobs` parallel items gets on a machine with `cores` cores: the cores shared evenly,
/// at least one each.
#[must_use]
pub fn threads_per_job(cores: usize, jobs: usize) -> usize {
    (cores / jobs.max(1)).max(1)
}

/// Loads `config` and applies `overrides` (`FIELD=VALUE`) in order.
///
/// # Errors
/// The configuration cannot be loaded, or an override is malformed or names no field.
pub fn load_config(config: &str, overrides: &[String]) -> Result<TrackConfig> {
    let mut out = crate::load_config(Path::new(config))?;
    for item in overrides {
        let (key, value) = item
            .split_once('=')
            .with_context(|| format!("--set {item}: expected FIELD=VALUE"))?;
        out.set(key.trim(), value.trim())
            .with_context(|| format!("--set {item}"))?;
    }
    Ok(out)
}

/// The files an item writes in `dir`.
#[must_use]
pub fn item_outputs(dir: &Path) -> Outputs {
    Outputs {
        trajectory: dir.join("trajectory.tum"),
        kitti: None,
        ply: Some(dir.join("points.ply")),
        plot: Some(dir.join("plot.png")),
        stats: Some(dir.join("stats.json")),
        frames_csv: Some(dir.join("frames.csv")),
    }
}

/// Tracks `item` into its folder under `out` and writes its record last; returns the record. `stop` ends
/// the item early (its frames so far are written, and it stays pending so that a later run redoes it).
pub fn run_item(item: &Item, out: &Path, options: &BatchOptions, stop: &AtomicBool) -> ItemRecord {
    let dir = item_dir(out, item);
    let started = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(|| track_item(item, &dir, options, stop)));
    let mut record = match outcome {
        Ok(Ok(record)) => record,
        Ok(Err(error)) => ItemRecord::without_frames(item, Status::Failed, Some(format!("{error:#}"))),
        Err(panic) => {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".to_owned());
            ItemRecord::without_frames(item, Status::Failed, Some(format!("internal error: {message}")))
        }
    };
    record.seconds = started.elapsed().as_secs_f64();
    record.frames_per_second = record.frames as f64 / record.seconds.max(1e-9);
    if record.status == Status::Pending {
        return record;
    }
    let written = std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating {}", dir.display()))
        .and_then(|()| write_record(&dir, &record));
    if let Err(error) = written {
        record.status = Status::Failed;
        record.error = Some(format!("{error:#}"));
    }
    record
}

/// The work of [`run_item`] that can fail.
fn track_item(item: &Item, dir: &Path, options: &BatchOptions, stop: &AtomicBool) -> Result<ItemRecord> {
    let input = item.input.display().to_string();
    // A record left from an earlier run is taken away first: until the new one is written, the item is not
    // done.
    let stale = dir.join(RECORD_FILE);
    if stale.exists() {
        std::fs::remove_file(&stale).with_context(|| format!("removing {}", stale.display()))?;
    }
    let settings = &item.settings;
    let mut overrides = options.set.clone();
    overrides.extend(settings.set.iter().cloned());
    let config = load_config(settings.config.as_deref().unwrap_or(&options.config), &overrides)
        .with_context(|| format!("{}: the configuration", item.name))?;
    let size = settings
        .size
        .as_deref()
        .map(str::parse::<Size>)
        .transpose()
        .with_context(|| format!("{}: the size", item.name))?;
    let reference = item
        .gt
        .as_deref()
        .map(load_trajectory)
        .transpose()
        .with_context(|| format!("{}: the ground truth", item.name))?;
    let source_options = SourceOptions {
        size: WorkingSize::choose(size, options.max_size),
        fps: settings.fps.unwrap_or(options.fps),
        ..SourceOptions::default()
    };
    let mut source = open_source(&item.input, &source_options, options.read_ahead)?;
    let networks = crate::models::load_networks(
        &options.model,
        options.provider,
        options.threads,
        &config,
        &options.roots,
    )
    .with_context(|| format!("loading the model in {}", options.model.display()))?;
    let mut tracker = AnyTracker::new(config, networks, &options.backend)?;
    let chosen = options.loop_store.as_ref();
    crate::loop_store::LoopStore::apply_chosen(chosen, &mut tracker, "--loop-store", |m| {
        eprintln!("dvo360: {}: {m}", item.name);
    })?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let outputs = item_outputs(dir);
    outputs.check()?;

    let started = Instant::now();
    let Tracked {
        tracker,
        ending,
        read,
    } = track_source(tracker, source.as_mut(), None, &input, stop, |_, _, _| {});
    let frames = tracker.frames();
    if frames == 0 {
        return Err(match ending {
            Ending::Failed(error) => error,
            _ => anyhow::anyhow!("{input}: no frames"),
        });
    }
    let config = tracker.config().clone();
    let backend = tracker.backend();
    let graphs = tracker.graphs();
    let store = tracker.loop_feature_store();
    let result = match ending {
        Ending::Complete => tracker.finish()?,
        _ => tracker.partial_result()?,
    };
    let run = Run {
        input: Some(&item.input),
        model: &options.model,
        backend,
        graphs,
        wall: started.elapsed(),
        read: Some(read),
        loop_store: store.as_deref(),
    };
    let stats = RunStats::new(&run, &config, &result);
    let Evaluated {
        evaluation,
        error: evaluation_error,
    } = outputs.write(&input, &stats, &result, reference.as_ref())?;
    // The spans as the statistics report them, with their times.
    let health = &stats.health;
    let (status, error) = match ending {
        Ending::Complete => (Status::Completed, evaluation_error.map(|e| format!("{e:#}"))),
        Ending::Interrupted => (Status::Pending, None),
        Ending::Failed(error) => (Status::Partial, Some(format!("{error:#}"))),
    };
    Ok(ItemRecord {
        name: item.name.clone(),
        input: item.input.clone(),
        status,
        frames,
        seconds: 0.0,
        frames_per_second: 0.0,
        lost_frames: health.lost,
        degraded_frames: health.degraded,
        lost_spans: health
            .spans
            .iter()
            .filter(|s| s.state == HealthState::Lost)
            .map(|s| LostSpan {
                first_frame: s.first_frame,
                last_frame: s.last_frame,
                start_s: s.start_s,
                end_s: s.end_s,
            })
            .collect(),
        ate_rmse: evaluation.as_ref().map(|e| e.ate.rmse),
        ate_percent: evaluation
            .as_ref()
            .zip(reference.as_ref())
            .map(|(e, r)| ate_percent(e, path_length(r))),
        error,
    })
}

/// Runs every item of `items` that [`needs_run`] under `out`, `jobs` at a time, each with
/// `options.threads` onnxruntime threads; `on_done` sees each record as its item finishes (from the worker
/// that ran it). `stop` lets running items end early and starts no new ones. Returns the summary of all
/// items, written to `out`.
///
/// # Errors
/// `out` cannot be created, or the summary cannot be written.
pub fn run_local(
    items: &[Item],
    out: &Path,
    options: &BatchOptions,
    jobs: usize,
    retry_failed: bool,
    stop: &AtomicBool,
    on_done: impl Fn(&ItemRecord) + Sync,
) -> Result<Summary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let todo: Vec<&Item> = items
        .iter()
        .filter(|item| needs_run(out, item, retry_failed))
        .collect();
    let next = AtomicUsize::new(0);
    // The summary is rewritten as items finish, so that it is current even if the batch is killed.
    let summary_lock = Mutex::new(());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, todo.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if stop.load(Ordering::SeqCst) {
                        break;
                    }
                    let Some(item) = todo.get(next.fetch_add(1, Ordering::SeqCst)) else {
                        break;
                    };
                    let record = run_item(item, out, options, stop);
                    on_done(&record);
                    if let Ok(_guard) = summary_lock.lock() {
                        // A summary that cannot be written now is written (or reported) at the end.
                        let _ = Summary::collect(out, items).write(out);
                    }
                }
            });
        }
    });
    let summary = Summary::collect(out, items);
    summary.write(out)?;
    Ok(summary)
}
