//! End-to-end tests of `dvo360 eval`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dvo360() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dvo360"))
}

/// A fresh directory under the system's temporary directory, unique to this process and test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dvo360-eval-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    dir
}

/// `n` poses at 20 Hz on a helix whose heading turns with it, as TUM lines; `scale` multiplies positions.
fn helix_tum(n: usize, scale: f64, time_offset: f64) -> String {
    let mut text = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..n {
        let s = i as f64 * 0.05;
        let (x, y, z) = (3.0 * s.cos(), 3.0 * s.sin(), 0.2 * s);
        let (qz, qw) = ((s / 2.0).sin(), (s / 2.0).cos());
        text += &format!(
            "{} {} {} {} 0 0 {qz} {qw}\n",
            100.0 + s + time_offset,
            scale * x,
            scale * y,
            scale * z
        );
    }
    text
}

/// The same helix as a EuRoC CSV (nanoseconds, scalar-first quaternion).
fn helix_euroc(n: usize) -> String {
    let mut text = String::from(
        "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n",
    );
    for i in 0..n {
        let s = i as f64 * 0.05;
        text += &format!(
            "{},{},{},{},{},0,0,{}\n",
            100_000_000_000u64 + 50_000_000 * i as u64,
            3.0 * s.cos(),
            3.0 * s.sin(),
            0.2 * s,
            (s / 2.0).cos(),
            (s / 2.0).sin()
        );
    }
    text
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
    path
}

fn run(args: &[&Path], extra: &[&str]) -> Output {
    dvo360()
        .arg("eval")
        .args(args)
        .args(extra)
        .output()
        .unwrap_or_else(|e| panic!("cannot run dvo360: {e}"))
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The number after `"key": ` inside the object that follows `"section": `.
fn json_number(json: &str, section: &str, key: &str) -> f64 {
    let missing = || panic!("no {section}.{key} in\n{json}");
    let start = json.find(&format!("\"{section}\": ")).unwrap_or_else(missing);
    let rest = &json[start..];
    let at = rest.find(&format!("\"{key}\": ")).unwrap_or_else(missing) + key.len() + 4;
    let end = rest[at..].find([',', '}', '\n']).unwrap_or_else(missing);
    let text = rest[at..at + end].trim();
    text.parse()
        .unwrap_or_else(|e| panic!("{section}.{key} = {text}: {e}"))
}

#[test]
fn a_scaled_copy_has_zero_error_after_sim3_and_the_table_shows_it() {
    let dir = scratch("scaled");
    let gt = write(&dir, "gt.txt", &helix_tum(120, 1.0, 0.0));
    let est = write(&dir, "est.txt", &helix_tum(120, 0.25, 0.004));
    let out = run(&[&gt, &est], &[]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", stderr(&out));
    for expected in [
        "ATE [m]",
        "RPE [m]",
        "RPE [deg]",
        "rmse",
        "sim3: scale 4.000000",
        "120 pairs",
    ] {
        assert!(text.contains(expected), "{expected} missing from\n{text}");
    }
    assert!(!stderr(&out).contains("warning"), "{}", stderr(&out));
}

#[test]
fn json_goes_to_the_named_file_or_to_standard_output() {
    let dir = scratch("json");
    let gt = write(&dir, "gt.txt", &helix_tum(100, 1.0, 0.0));
    let est = write(&dir, "est.txt", &helix_tum(100, 2.0, 0.0));
    let json_path = dir.join("out.json");
    let out = run(
        &[&gt, &est],
        &[
            "--align",
            "se3",
            "--delta",
            "4",
            "--json",
            json_path.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("ATE [m]"), "the table is printed too");
    let json = std::fs::read_to_string(&json_path).unwrap();
    assert!(json.contains("\"alignment\": \"se3\""), "{json}");
    assert_eq!(json_number(&json, "transform", "scale"), 1.0);
    assert_eq!(json_number(&json, "rpe", "delta"), 4.0);
    // The first count inside "rpe" is that of its translation part.
    assert_eq!(json_number(&json, "rpe", "count"), 24.0);
    assert!(
        json_number(&json, "ate", "rmse") > 0.5,
        "rigid alignment leaves the scale error"
    );

    let out = run(&[&gt, &est], &["--align", "sim3", "--json", "-"]);
    let json = stdout(&out);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        json.trim_start().starts_with('{') && !json.contains("ATE [m]"),
        "{json}"
    );
    assert!(json_number(&json, "ate", "max") < 1e-9, "{json}");
    assert!((json_number(&json, "transform", "scale") - 0.5).abs() < 1e-12);
    assert_eq!(json_number(&json, "coverage", "coverage"), 1.0);
}

#[test]
fn euroc_csv_ground_truth_is_detected_by_extension() {
    let dir = scratch("euroc");
    let gt = write(&dir, "data.csv", &helix_euroc(80));
    let est = write(&dir, "est.txt", &helix_tum(80, 1.0, 0.0));
    let out = run(&[&gt, &est], &["--align", "none", "--json", "-"]);
    let json = stdout(&out);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(json_number(&json, "matched", "matched"), 80.0);
    assert!(json_number(&json, "ate", "max") < 1e-12, "{json}");
    assert!(json_number(&json, "rotation_deg", "max") < 1e-9, "{json}");
}

#[test]
fn dropped_frames_lower_the_coverage() {
    let dir = scratch("coverage");
    let gt = write(&dir, "gt.txt", &helix_tum(100, 1.0, 0.0));
    let est_text: String = helix_tum(100, 1.0, 0.0)
        .lines()
        .enumerate()
        .filter(|(i, _)| !(20..45).contains(i))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let est = write(&dir, "est.txt", &est_text);
    let out = run(&[&gt, &est], &["--json", "-"]);
    let json = stdout(&out);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(json_number(&json, "matched", "matched"), 75.0);
    assert_eq!(json_number(&json, "coverage", "coverage"), 0.75);
    // Every pose the estimate has found its partner: nothing to warn of.
    assert!(!stderr(&out).contains("warning"), "{}", stderr(&out));
}

#[test]
fn an_estimate_timed_at_another_rate_is_evaluated_with_a_warning_that_says_so() {
    let dir = scratch("rate");
    let gt = write(&dir, "gt.txt", &helix_tum(120, 1.0, 0.0));
    // The same poses timed six times too fast, as the frames of a 20 frames/s video read at 120 per second: the
    // ground truth's first 20 poses find the estimate's every sixth, its 21st the estimate's last (within 0.01 s).
    let est_text: String = helix_tum(120, 1.0, 0.0)
        .lines()
        .map(|line| match line.split_once(' ') {
            Some((t, rest)) if !line.starts_with('#') => {
                let t: f64 = t.parse().unwrap();
                format!("{} {rest}\n", 100.0 + (t - 100.0) / 6.0)
            }
            _ => format!("{line}\n"),
        })
        .collect();
    let est = write(&dir, "est.txt", &est_text);
    let out = run(&[&gt, &est], &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let warning = stderr(&out);
    for part in [
        "dvo360: warning: only 21 of the 120 estimated poses",
        "0.0083 s apart (120.000 per second), the ground truth's 0.0500 s apart (20.000 per second)",
        "--fps",
    ] {
        assert!(warning.contains(part), "{part:?} missing from\n{warning}");
    }
    assert!(stdout(&out).contains("21 pairs"), "{}", stdout(&out));
}

#[test]
fn a_missing_file_is_named() {
    let dir = scratch("missing");
    let gt = write(&dir, "gt.txt", &helix_tum(10, 1.0, 0.0));
    let absent = dir.join("absent.txt");
    for args in [[gt.as_path(), &absent], [&absent, &gt]] {
        let out = run(&args, &[]);
        assert_eq!(out.status.code(), Some(1));
        let err = stderr(&out);
        assert!(
            err.contains(&format!("cannot open {}", absent.display())),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn parse_errors_name_the_file_and_line() {
    let dir = scratch("parse");
    let gt = write(&dir, "gt.txt", &helix_tum(10, 1.0, 0.0));
    let bad = write(&dir, "bad.txt", "# header\n1 0 0 0 0 0 0 1\n2 0 0 0 0\n");
    let out = run(&[&gt, &bad], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains(&format!(
            "{}:3: expected 8 numbers (timestamp tx ty tz qx qy qz qw), found 5",
            bad.display()
        )),
        "{err}"
    );
    let bad_csv = write(&dir, "bad.csv", "1000,0,0,0,1,0,0,0\n900,0,0,0,1,0,0,0\n");
    let out = run(&[&bad_csv, &gt], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains(&format!("{}:2: timestamp", bad_csv.display())),
        "{err}"
    );
    let empty = write(&dir, "empty.txt", "# nothing here\n");
    let out = run(&[&gt, &empty], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("empty.txt: no poses found"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn evaluation_errors_name_both_files() {
    let dir = scratch("noassoc");
    let gt = write(&dir, "gt.txt", &helix_tum(50, 1.0, 0.0));
    let late = write(&dir, "late.txt", &helix_tum(50, 1.0, 500.0));
    let out = run(&[&gt, &late], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains(&format!(
            "cannot evaluate {} against {}",
            late.display(),
            gt.display()
        )) && err.contains("no estimated pose lies within 0.01 s"),
        "{err}"
    );
    let out = run(&[&gt, &gt], &["--delta", "50"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("needs at least 51 associated poses, found 50"));
}

#[test]
fn bad_options_are_usage_errors() {
    let dir = scratch("usage");
    let gt = write(&dir, "gt.txt", &helix_tum(10, 1.0, 0.0));
    for extra in [
        &["--align", "affine"][..],
        &["--delta", "0"][..],
        &["--max-dt", "soon"][..],
    ] {
        let out = run(&[&gt, &gt], extra);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
    }
    let out = run(&[&gt, &gt], &["--max-dt=-1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("max_dt = -1"), "{}", stderr(&out));
}
