//! `dvo360 info`: what this installation runs on.

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use serde::Serialize;

use crate::runtime;

/// Arguments of `dvo360 info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Prints the report; fails (exit 1) when the ONNX Runtime library cannot be found or loaded.
pub fn run(args: &InfoArgs) -> Result<ExitCode> {
    let version = env!("CARGO_PKG_VERSION");
    let located = runtime::locate_onnxruntime();
    let loaded = located
        .as_ref()
        .map_err(|e| e.to_string())
        .and_then(|path| runtime::load_onnxruntime(path).map_err(|e| format!("{e:#}")));
    let (path_text, source_text) = match &located {
        Ok(found) => {
            // The set-up's link resolves to the versioned file inside the wheel, which names the version.
            let resolved = std::fs::canonicalize(&found.path).unwrap_or_else(|_| found.path.clone());
            (resolved.display().to_string(), found.source.to_string())
        }
        Err(_) => (String::new(), String::new()),
    };
    if args.json {
        let (ok, detail) = match &loaded {
            Ok(build) => (true, build.clone()),
            Err(e) => (false, e.clone()),
        };
        let report = Report {
            dvo360: version,
            onnxruntime: Runtime {
                path: &path_text,
                found_by: &source_text,
                loaded: ok,
                detail: &detail,
            },
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("dvo360 {version}");
        match &loaded {
            Ok(build) => {
                println!("onnxruntime: {path_text} (found by {source_text})");
                println!("onnxruntime build: {build}");
            }
            Err(e) => println!("onnxruntime: not available: {e}"),
        }
    }
    Ok(if loaded.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The report of `dvo360 info --json`.
#[derive(Serialize)]
struct Report<'a> {
    dvo360: &'a str,
    onnxruntime: Runtime<'a>,
}

/// The ONNX Runtime library: where it is, how it was found, whether it loads (and its build, or why not).
#[derive(Serialize)]
struct Runtime<'a> {
    path: &'a str,
    found_by: &'a str,
    loaded: bool,
    detail: &'a str,
}
