//! What the `dvo360 track` test binaries share: the executable, the classic model, runs that echo their
//! output, scratch folders and TUM files read back. Each binary uses its own part of it.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dvo360_core::trajectory::{Trajectory, tum};

/// The `dvo360` executable, finding the repository's models/ and .venv/ above itself.
pub fn dvo360() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_dvo360"));
    command.env_remove("DVO360_MODELS");
    command
}

/// The shipped classic model.
pub fn classic() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/classic")
}

/// The shipped learned model.
pub fn das128() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/das128")
}

/// Runs `command`, printing its stdout and stderr for a failing test's log.
pub fn run(command: &mut Command) -> Output {
    let output = command.output().expect("dvo360 runs");
    eprintln!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// Where [`scratch`] puts the folder `label` of test binary `binary`, without touching it.
pub fn scratch_path(binary: &str, label: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dvo360-cli-{binary}-{}-{label}", std::process::id()))
}

/// A fresh folder `dvo360-cli-{binary}-{pid}-{label}` in the temporary directory.
pub fn scratch(binary: &str, label: &str) -> PathBuf {
    let dir = scratch_path(binary, label);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The TUM trajectory at `path`.
pub fn read(path: &Path) -> Trajectory {
    tum::parse(
        &std::fs::read_to_string(path).unwrap(),
        &path.display().to_string(),
    )
    .unwrap()
}
