//! Integration tests of dvo360-gpu, built as one binary.
//!
//! GPU tests run on whatever Vulkan adapter exists (lavapipe on machines without a GPU, which `make setup`
//! installs) and skip with a visible message only when no adapter at all can be created.

#![allow(clippy::unwrap_used)]

mod assembly;
mod schur;
mod shader_validation;

use std::sync::{Arc, OnceLock};

use dvo360_core::ba::{AssemblyInput, BaProblem, Patch, PatchColumns, PoseWindow, ResidualParams};
use dvo360_gpu::{AdapterChoice, GpuContext};
use faer::Par;

/// The shared context, or `None` (after printing why) when no adapter exists.
pub fn context() -> Option<Arc<GpuContext>> {
    static CONTEXT: OnceLock<Option<Arc<GpuContext>>> = OnceLock::new();
    CONTEXT
        .get_or_init(|| match GpuContext::new(AdapterChoice::Any) {
            Ok(context) => {
                eprintln!(
                    "GPU tests on {} ({:?})",
                    context.adapter_info.name, context.adapter_info.device_type
                );
                Some(Arc::new(context))
            }
            Err(err) => {
                eprintln!("SKIPPED: GPU tests need a Vulkan adapter: {err}");
                None
            }
        })
        .clone()
}

/// The assembly input of `problem` with `window`, `residual` and `columns`, sequential on the CPU.
pub fn seq_input<'a>(
    problem: &BaProblem<'a>,
    window: PoseWindow,
    residual: &'a ResidualParams,
    columns: &'a PatchColumns,
) -> AssemblyInput<'a> {
    AssemblyInput {
        problem: *problem,
        window,
        residual,
        columns,
        par: Par::Seq,
    }
}

/// Checks inverse ranges after whole bundle-adjustment calls on the GPU against the CPU's: each within 1e-5
/// relative.
///
/// The f32 assembly leaves the normal equations about 1e-7 relative off the f64 ones; Gauss–Newton carries
/// that into each inverse range in proportion to how poorly its patch is constrained. With the residual formed
/// as a small angle in the target's frame (`shaders/ba_assembly.wgsl`) the worst patch of these problems comes
/// out below 5e-6 relative (it was 1.2e-5 with the residual as a difference of pixel coordinates).
pub fn assert_inverse_ranges_agree(cpu: &[Patch], gpu: &[Patch], label: &str) {
    let errors: Vec<f64> = cpu
        .iter()
        .zip(gpu)
        .map(|(a, b)| ((a.inverse_range - b.inverse_range) / a.inverse_range).abs())
        .collect();
    let (worst, k) = errors
        .iter()
        .enumerate()
        .fold((0.0f64, 0), |m, (k, &e)| if e > m.0 { (e, k) } else { m });
    eprintln!(
        "{label}: inverse ranges: worst {worst:.2e} relative (patch {k} of {})",
        errors.len()
    );
    assert!(
        worst <= 1e-5,
        "{label} patch {k}: {} vs {} ({worst:.2e} relative)",
        cpu[k].inverse_range,
        gpu[k].inverse_range
    );
}
