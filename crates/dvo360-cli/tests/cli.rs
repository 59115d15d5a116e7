//! End-to-end tests of the `dvo360` binary.

use std::process::Command;

fn dvo360() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dvo360"))
}

#[test]
fn help_lists_the_subcommands() {
    let out = dvo360().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("info"), "{text}");
}

#[test]
fn info_loads_onnxruntime_from_the_environment() {
    // cargo sets ORT_DYLIB_PATH for tests from .cargo/config.toml.
    let out = dvo360().args(["info", "--json"]).output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("\"loaded\": true") && text.contains("\"found_by\": \"ORT_DYLIB_PATH\""),
        "{text}"
    );
    assert!(
        text.contains("libonnxruntime.so.1.31"),
        "expected the onnxruntime 1.31 wheel's library: {text}"
    );
    assert!(text.contains("ORT Build Info"), "{text}");
}

#[test]
fn info_finds_the_venv_link_without_the_environment() {
    let out = dvo360()
        .args(["info", "--json"])
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("\"found_by\": \".venv/ort/libonnxruntime.so\""),
        "{text}"
    );
}

#[test]
fn a_wrong_library_path_is_a_clear_error() {
    let out = dvo360()
        .arg("info")
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("/nonexistent/libonnxruntime.so") && text.contains("does not name a file"),
        "{text}"
    );
}

#[test]
fn an_unknown_subcommand_fails_with_usage() {
    let out = dvo360().arg("frobnicate").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}
