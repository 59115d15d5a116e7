//! Integration tests of dvo360-gpu, built as one binary.
//!
//! GPU tests run on whatever Vulkan adapter exists (lavapipe on machines without a GPU, which `make setup`
//! installs) and skip with a visible message only when no adapter at all can be created.

#![allow(clippy::unwrap_used)]

mod assembly;
mod schur;
mod shader_validation;

use std::sync::{Arc, OnceLock};

use dvo360_core::ba::Patch;
use dvo360_gpu::{AdapterChoice, GpuContext};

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

/// Checks inverse ranges after whole bundle-adjustment calls on the GPU against the CPU's: within 1e-5 relative
/// for at least 99 % of the patches and within 5e-5 relative for every one.
///
/// The f32 assembly leaves the normal equations about 1e-7 relative off the f64 ones; Gauss–Newton carries
/// that into each inverse range in proportion to how poorly its patch is constrained. The worst-constrained
/// patches of these problems come out 1–3e-5 relative off (the same holds with `B`, `E`, `C`, `u` read back
/// and reduced and retracted on the host in f64), the rest well below 1e-5.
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
    let above = errors.iter().filter(|&&e| e > 1e-5).count();
    eprintln!(
        "{label}: inverse ranges: worst {worst:.2e} (patch {k}), {above} of {} above 1e-5",
        errors.len()
    );
    assert!(
        worst < 5e-5,
        "{label} patch {k}: {} vs {} ({worst:.2e} relative)",
        cpu[k].inverse_range,
        gpu[k].inverse_range
    );
    assert!(
        100 * above <= errors.len(),
        "{label}: {above} of {} patches above 1e-5",
        errors.len()
    );
}
