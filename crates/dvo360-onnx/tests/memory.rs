//! The process's memory under the tracker's pattern of update calls: an edge count that grows from frame to
//! frame. The update session plans one block per run for its intermediate tensors (its memory pattern); an
//! arena that extended itself by exactly each request would add a new region for every larger run and never
//! reuse the freed smaller ones, so its size would be the sum of every working set seen (on a 300-frame walk
//! with `models/classic` at 256×128, 565 MB of resident memory against 264 MB). The shared arena extends by
//! powers of two, so it holds a bounded multiple of the largest working set.
//!
//! A test binary of its own: the arena is the process's, and no other test's sessions may allocate from it
//! while the resident memory is read.

#![allow(clippy::unwrap_used)]

#[allow(dead_code)]
#[path = "integration/common.rs"]
mod common;

use dvo360_core::ba::Edge;
use dvo360_core::net::{CORR_DIM, EdgeGraph, Networks, UpdateInput, UpdateOutput};
use dvo360_onnx::OnnxNetworks;

use common::{config, root};

/// Patches per frame and edges per patch of the synthetic graphs (a `fast`-like patch graph).
const PATCHES: u32 = 48;
const TARGETS: u32 = 8;

/// Resident memory of this process in bytes (`VmRSS`).
fn resident_bytes() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    let kib: usize = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    kib << 10
}

/// A patch graph of about `edges` edges: each patch joined to the [`TARGETS`] frames after its own.
fn graph(edges: usize) -> EdgeGraph {
    let patches = edges.div_ceil(TARGETS as usize) as u32;
    let list: Vec<Edge> = (0..patches)
        .flat_map(|k| {
            let source = k / PATCHES;
            (1..=TARGETS).map(move |t| Edge {
                source,
                target: source + t,
                patch: k,
            })
        })
        .collect();
    EdgeGraph::from_edges(&list).unwrap()
}

/// Runs the update once on `graph` with fixed inputs; the values do not change the memory a run takes.
fn run(networks: &mut OnnxNetworks, graph: &EdgeGraph, out: &mut UpdateOutput) {
    let dims = networks.dims();
    let edges = graph.edges();
    let net = vec![0.0f32; edges * dims.hidden];
    let inp = vec![0.1f32; edges * dims.imap];
    let corr = vec![0.2f32; edges * CORR_DIM];
    let input = UpdateInput {
        net: &net,
        inp: &inp,
        corr: &corr,
        graph,
    };
    networks.update(&input, out).unwrap();
    assert_eq!(out.delta.len(), 2 * edges);
}

#[test]
#[cfg(target_os = "linux")]
fn growing_edge_counts_keep_the_arena_near_the_largest_working_set() {
    let mut networks = OnnxNetworks::load(&root().join("models/classic"), &config()).unwrap();
    assert!(networks.shares_memory_arena());
    let mut out = UpdateOutput::default();
    // The first run sets up the session (its threads, kernels, the first arena region).
    run(&mut networks, &graph(200), &mut out);
    let start = resident_bytes();
    // One run larger than any before takes about its working set: 3.5 KB an edge for the classic model.
    let (first, largest) = (1_600, 6_400);
    run(&mut networks, &graph(first), &mut out);
    let one = resident_bytes().saturating_sub(start);
    assert!(one > 0, "a run of {first} edges took no memory");
    let after_one = resident_bytes();
    // Then 16 runs, each larger than the last, up to four times the first.
    for edges in (first + 100..=largest).step_by(300) {
        run(&mut networks, &graph(edges), &mut out);
    }
    let grown = resident_bytes().saturating_sub(after_one);
    // The working set scales with the edges, so the largest is about `one · largest / first`; regions that
    // double hold at most four times that (the last region under twice the largest request, the ones before
    // it together no larger). Regions of exactly each request would hold the sum of all 16 working sets,
    // about ten times the largest (measured: 9.2 · one with doubling regions, 43 · one with exact ones).
    let bound = 4 * one * largest / first;
    assert!(
        grown <= bound,
        "16 growing update runs added {grown} bytes of resident memory, over {bound} (four times the largest \
         working set, one run of {first} edges having taken {one})"
    );
}
