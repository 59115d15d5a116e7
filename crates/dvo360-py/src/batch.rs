//! The batch runner of `dvo360 batch` for `dvo360_rs.batch`: plans, single items (one Ray task each), local
//! runs and summaries, with items, records and summaries crossing as JSON text (the Python side turns them
//! into dicts). Every call that tracks runs without the GIL.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use dvo360_app::Backend;
use dvo360_app::batch::{self, BatchOptions, Item, ItemRecord, Summary};
use dvo360_io::Size;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::error;
use crate::runtime::{ModelChoice, parse_ba};

fn json<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(format!("formatting JSON: {e}")))
}

fn items_from(items: &str) -> PyResult<Vec<Item>> {
    serde_json::from_str(items)
        .map_err(|e| error::value(format!("items: expected a JSON list of items: {e}")))
}

fn failure(error: &anyhow::Error) -> PyErr {
    error::value(format!("{error:#}"))
}

/// The items of a folder or manifest, as a JSON list.
#[pyfunction]
pub fn batch_plan(inputs: PathBuf) -> PyResult<String> {
    json(&batch::plan(&inputs).map_err(|e| failure(&e))?)
}

/// Whether `item` (JSON) must run under `out`: no record, or a failed one with `retry_failed`.
#[pyfunction]
pub fn batch_needs_run(item: &str, out: PathBuf, retry_failed: bool) -> PyResult<bool> {
    let item: Item = serde_json::from_str(item).map_err(|e| error::value(format!("item: {e}")))?;
    Ok(batch::needs_run(&out, &item, retry_failed))
}

/// Collects the records of `items` (a JSON list) under `out`, writes `summary.csv` and `summary.json`, and
/// returns the summary as JSON.
#[pyfunction]
pub fn batch_summary(py: Python<'_>, items: &str, out: PathBuf) -> PyResult<String> {
    let items = items_from(items)?;
    let summary = py.detach(|| {
        let summary = Summary::collect(&out, &items);
        summary.write(&out).map(|()| summary)
    });
    json(&summary.map_err(|e| failure(&e))?)
}

/// The batch options as `dvo360_rs.batch` passes them (JSON): every key but `model` and `max_size` given.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    model: Option<PathBuf>,
    config: String,
    set: Vec<String>,
    max_size: Option<(usize, usize)>,
    ba: String,
    provider: String,
    fps: f64,
}

/// The batch options from their JSON text, with `threads` onnxruntime threads per item (the model folder
/// resolved, the configuration checked, the backend chosen).
fn options(py: Python<'_>, options: &str, threads: usize) -> PyResult<BatchOptions> {
    let o: Options =
        serde_json::from_str(options).map_err(|e| error::value(format!("batch options: {e}")))?;
    let choice = ModelChoice::new(py, o.model, &o.provider, threads)?;
    let dir = dvo360_app::models::model_dir(choice.dir.as_deref(), &choice.roots).map_err(error::onnx)?;
    batch::load_config(&o.config, &o.set).map_err(|e| failure(&e))?;
    let backend = Backend::select(parse_ba(&o.ba)?, |_| {}).map_err(|e| error::gpu(&e))?;
    Ok(BatchOptions {
        model: dir,
        roots: choice.roots,
        config: o.config,
        set: o.set,
        max_size: o.max_size.map(|(w, h)| Size::new(w, h)),
        provider: choice.provider,
        backend,
        threads,
        fps: o.fps,
        read_ahead: dvo360_app::outputs::DEFAULT_READ_AHEAD,
        loop_store: None,
    })
}

/// Tracks one item (JSON) into its folder under `out` with `options` (JSON) and `threads` onnxruntime
/// threads, writes its record last, and returns the record as JSON. Failures of the item are in the record,
/// not raised.
#[pyfunction]
pub fn batch_run_item(
    py: Python<'_>,
    item: &str,
    out: PathBuf,
    options: &str,
    threads: usize,
) -> PyResult<String> {
    let item: Item = serde_json::from_str(item).map_err(|e| error::value(format!("item: {e}")))?;
    let options = self::options(py, options, threads)?;
    let stop = AtomicBool::new(false);
    let record = py.detach(|| batch::run_item(&item, &out, &options, &stop));
    json(&record)
}

/// Runs every item of `items` (JSON) that needs it under `out` with `options` (JSON), `jobs` at a time,
/// calling `on_done` with each record (JSON) as its item finishes; returns the summary as JSON. Each item
/// gets the cores divided by `jobs` as onnxruntime threads. Ctrl-C stops new items.
#[pyfunction]
#[pyo3(signature = (items, out, options, *, jobs=1, retry_failed=false, on_done=None))]
pub fn batch_run_local(
    py: Python<'_>,
    items: &str,
    out: PathBuf,
    options: &str,
    jobs: usize,
    retry_failed: bool,
    on_done: Option<Py<PyAny>>,
) -> PyResult<String> {
    let items = items_from(items)?;
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let options = self::options(py, options, batch::threads_per_job(cores, jobs))?;
    let stop = AtomicBool::new(false);
    // The first error of a callback (or a KeyboardInterrupt) stops the batch and is raised at the end.
    let raised: Mutex<Option<PyErr>> = Mutex::new(None);
    let summary = py.detach(|| {
        batch::run_local(
            &items,
            &out,
            &options,
            jobs,
            retry_failed,
            &stop,
            |record: &ItemRecord| {
                let outcome = Python::attach(|py| -> PyResult<()> {
                    if let Some(callback) = &on_done {
                        callback.call1(py, (json(record)?,))?;
                    }
                    py.check_signals()
                });
                if let Err(e) = outcome {
                    stop.store(true, std::sync::atomic::Ordering::SeqCst);
                    if let Ok(mut slot) = raised.lock() {
                        slot.get_or_insert(e);
                    }
                }
            },
        )
    });
    if let Some(e) = raised.into_inner().ok().flatten() {
        return Err(e);
    }
    json(&summary.map_err(|e| failure(&e))?)
}
