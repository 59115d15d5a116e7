//! The runtime's bundle adjustment against the differentiable PyTorch version used in training
//! (`export/train/ba.py`), on the seeded problems of `tests/data/ba_parity` (written by
//! `python -m export.fixtures ba_parity`, which `tests/python/test_train.py` keeps in step with the Python code).
//!
//! Both run two Gauss–Newton iterations in f64 on the same inputs, with the same mask, damping and clamps, but
//! with different summation orders and factorisations (faer vs LAPACK). Tolerance: 1e-9 absolute on every
//! rotation-matrix entry and translation component (the scene spans about 1 unit) and 1e-9 relative on every
//! inverse range.

use std::path::{Path, PathBuf};

use dvo360_core::ba::{BaParams, BundleAdjuster, Edge, Observations, Patch, ResidualMode};
use dvo360_core::camera::Intrinsics;
use dvo360_core::lie::Se3;

struct Fixture {
    intrinsics: Intrinsics,
    t0: usize,
    t1: usize,
    iterations: usize,
    mode: ResidualMode,
    poses: Vec<Se3>,
    patches: Vec<Patch>,
    edges: Vec<Edge>,
    targets: Vec<[f64; 2]>,
    weights: Vec<[f64; 2]>,
    expected_poses: Vec<[f64; 12]>,
    expected_inverse_ranges: Vec<f64>,
}

fn fixture_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/ba_parity")
        .join(name)
}

/// Lines without comments or blanks, each split into fields.
fn records(text: &str) -> Vec<Vec<&str>> {
    text.lines()
        .map(|line| {
            line.split('#')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect::<Vec<_>>()
        })
        .filter(|fields| !fields.is_empty())
        .collect()
}

fn numbers<const N: usize>(fields: &[&str]) -> [f64; N] {
    assert_eq!(fields.len(), N, "expected {N} numbers, found {fields:?}");
    let mut out = [0.0; N];
    for (slot, field) in out.iter_mut().zip(fields) {
        *slot = field
            .parse()
            .unwrap_or_else(|e| panic!("{field:?} is not a number: {e}"));
    }
    out
}

/// Reads the records of a fixture in order.
struct Cursor<'a> {
    path: PathBuf,
    rows: Vec<Vec<&'a str>>,
    at: usize,
}

impl<'a> Cursor<'a> {
    /// The fields after `key` of the next record, which must start with `key`.
    fn header(&mut self, key: &str) -> Vec<&'a str> {
        let row = self.rows[self.at].clone();
        assert_eq!(
            row[0],
            key,
            "{}: expected a `{key}` line, found {row:?}",
            self.path.display()
        );
        self.at += 1;
        row[1..].to_vec()
    }

    /// The count after `key`.
    fn count(&mut self, key: &str) -> usize {
        let fields = self.header(key);
        fields[0]
            .parse()
            .unwrap_or_else(|e| panic!("{}: bad count {fields:?}: {e}", self.path.display()))
    }

    /// The next record as `N` numbers.
    fn numbers<const N: usize>(&mut self) -> [f64; N] {
        let row = numbers::<N>(&self.rows[self.at]);
        self.at += 1;
        row
    }
}

fn read_fixture(name: &str) -> Fixture {
    let path = fixture_path(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut c = Cursor {
        path: path.clone(),
        rows: records(&text),
        at: 0,
    };
    let k = numbers::<4>(&c.header("intrinsics"));
    let window = numbers::<3>(&c.header("window")).map(|v| v as usize);
    let mode = match c.header("mode")[0] {
        "seam_aware" => ResidualMode::SeamAware,
        "reference" => ResidualMode::Reference,
        other => panic!("{}: unknown mode {other}", path.display()),
    };
    let n = c.count("poses");
    let poses = (0..n).map(|_| Se3::from_array(c.numbers::<7>())).collect();
    let n = c.count("patches");
    let patches = (0..n)
        .map(|_| {
            let [x, y, inverse_range] = c.numbers::<3>();
            Patch { x, y, inverse_range }
        })
        .collect();
    let n = c.count("edges");
    let (mut edges, mut targets, mut weights) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let v = c.numbers::<7>();
        edges.push(Edge {
            source: v[0] as u32,
            target: v[1] as u32,
            patch: v[2] as u32,
        });
        targets.push([v[3], v[4]]);
        weights.push([v[5], v[6]]);
    }
    let n = c.count("expected_poses");
    let expected_poses = (0..n).map(|_| c.numbers::<12>()).collect();
    let n = c.count("expected_patches");
    let expected_inverse_ranges = (0..n).map(|_| c.numbers::<1>()[0]).collect();
    Fixture {
        intrinsics: Intrinsics {
            fx: k[0],
            fy: k[1],
            cx: k[2],
            cy: k[3],
        },
        t0: window[0],
        t1: window[1],
        iterations: window[2],
        mode,
        poses,
        patches,
        edges,
        targets,
        weights,
        expected_poses,
        expected_inverse_ranges,
    }
}

fn check(name: &str) {
    let f = read_fixture(name);
    let mut poses = f.poses.clone();
    let mut patches = f.patches.clone();
    let mut params = BaParams::new(f.t0, f.t1);
    params.iterations = f.iterations;
    params.residual.mode = f.mode;
    let report = BundleAdjuster::new()
        .run(
            &f.intrinsics,
            &mut poses,
            &mut patches,
            Observations {
                edges: &f.edges,
                targets: &f.targets,
                weights: &f.weights,
            },
            &params,
        )
        .unwrap_or_else(|e| panic!("{name}: bundle adjustment failed: {e}"));
    assert_eq!(report.iterations, f.iterations, "{name}: every iteration applies");
    let mut moved = 0.0f64;
    for (index, (pose, expected)) in poses.iter().zip(&f.expected_poses).enumerate() {
        let r = pose.rotation_matrix();
        let t = pose.translation;
        let found = [
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
            t.x,
            t.y,
            t.z,
        ];
        for (c, (a, b)) in found.iter().zip(expected).enumerate() {
            assert!(
                (a - b).abs() <= 1e-9,
                "{name}: pose {index} entry {c}: rust {a}, torch {b}"
            );
        }
        moved = moved.max((t - f.poses[index].translation).norm());
    }
    assert!(
        moved > 1e-3,
        "{name}: the problem must move the poses (moved {moved})"
    );
    for (index, (patch, expected)) in patches.iter().zip(&f.expected_inverse_ranges).enumerate() {
        let (a, b) = (patch.inverse_range, *expected);
        assert!(
            (a - b).abs() <= 1e-9 * b.abs(),
            "{name}: patch {index} inverse range: rust {a}, torch {b}"
        );
    }
}

#[test]
fn seam_aware_bundle_adjustment_matches_the_training_implementation() {
    check("seam_aware.txt");
}

#[test]
fn reference_bundle_adjustment_matches_the_training_implementation() {
    check("reference.txt");
}
