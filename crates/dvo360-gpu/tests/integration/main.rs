//! Integration tests of dvo360-gpu, built as one binary.
//!
//! GPU tests run on whatever Vulkan adapter exists (lavapipe on machines without a GPU, which `make setup`
//! installs) and skip with a visible message only when no adapter at all can be created.

#![allow(clippy::unwrap_used)]

mod assembly;
mod shader_validation;

use std::sync::{Arc, OnceLock};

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
