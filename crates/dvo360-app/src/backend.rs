//! Where the bundle adjustment runs, chosen the same way (with the same fall-back message) by every front end.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use dvo360_gpu::{AdapterChoice, GpuContext, GpuError};

/// The requested bundle-adjustment backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BaChoice {
    /// A hardware GPU if one exists, else the CPU (with [`fallback_message`]).
    #[default]
    Auto,
    /// The CPU (faer).
    Cpu,
    /// The GPU through wgpu; any adapter, CPU adapters such as lavapipe included.
    Gpu,
}

impl BaChoice {
    /// `"auto"`, `"cpu"` or `"gpu"`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
        }
    }
}

/// A name that is no [`BaChoice`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("ba = {0:?}: expected \"auto\", \"cpu\" or \"gpu\"")]
pub struct UnknownBa(pub String);

impl FromStr for BaChoice {
    type Err = UnknownBa;

    fn from_str(name: &str) -> Result<Self, UnknownBa> {
        match name {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            _ => Err(UnknownBa(name.to_owned())),
        }
    }
}

impl fmt::Display for BaChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The backend in use.
#[derive(Clone, Debug)]
pub enum Backend {
    /// The CPU.
    Cpu,
    /// A GPU device.
    Gpu(Arc<GpuContext>),
}

/// What is reported when [`BaChoice::Auto`] finds no hardware GPU and runs on the CPU, with the error's causes.
#[must_use]
pub fn fallback_message(error: &GpuError) -> String {
    let error = dvo360_core::ErrorChain(error);
    format!("bundle adjustment on the CPU (no hardware GPU adapter: {error})")
}

impl Backend {
    /// The backend for `choice`. [`BaChoice::Auto`] without a hardware adapter gives the CPU and hands
    /// [`fallback_message`] to `fallback`; [`BaChoice::Gpu`] without any adapter is an error.
    pub fn select(choice: BaChoice, fallback: impl FnOnce(&str)) -> Result<Self, GpuError> {
        match choice {
            BaChoice::Cpu => Ok(Self::Cpu),
            BaChoice::Gpu => Ok(Self::Gpu(Arc::new(GpuContext::new(AdapterChoice::Any)?))),
            // Probing for a hardware adapter is not something the user asked for: what the Vulkan loader and
            // its drivers print meanwhile (on a headless machine `XDG_RUNTIME_DIR is invalid or not set`) is
            // kept from them; the fall-back message says what was found.
            BaChoice::Auto => match without_stderr(|| GpuContext::new(AdapterChoice::Hardware)) {
                Ok(context) => Ok(Self::Gpu(Arc::new(context))),
                Err(error) => {
                    fallback(&fallback_message(&error));
                    Ok(Self::Cpu)
                }
            },
        }
    }

    /// `"cpu"` or `"gpu"`, as the statistics name it.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Gpu(_) => "gpu",
        }
    }
}

/// Runs `f` with the process's standard error (file descriptor 2) sent to `/dev/null`, and restores it. If
/// the redirection cannot be made, `f` runs with standard error as it is. Other threads writing to standard
/// error meanwhile are silenced too.
pub fn without_stderr<T>(f: impl FnOnce() -> T) -> T {
    let saved = nix::unistd::dup(std::io::stderr());
    let null = std::fs::OpenOptions::new().write(true).open("/dev/null");
    let (Ok(saved), Ok(null)) = (saved, null) else {
        return f();
    };
    if nix::unistd::dup2_stderr(&null).is_err() {
        return f();
    }
    let out = f();
    // Restoring cannot fail for a descriptor that was just duplicated; if it did, stderr would stay silent.
    let _ = nix::unistd::dup2_stderr(&saved);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back() {
        for choice in [BaChoice::Auto, BaChoice::Cpu, BaChoice::Gpu] {
            assert_eq!(choice.name().parse::<BaChoice>().unwrap(), choice);
        }
        let e = "tpu".parse::<BaChoice>().unwrap_err().to_string();
        assert!(e.contains("tpu") && e.contains("\"gpu\""), "{e}");
    }

    #[test]
    fn auto_reports_its_fall_back() {
        let mut message = None;
        let backend = Backend::select(BaChoice::Auto, |m| message = Some(m.to_owned())).unwrap();
        match backend {
            Backend::Cpu => assert!(
                message
                    .unwrap()
                    .starts_with("bundle adjustment on the CPU (no hardware GPU adapter: ")
            ),
            Backend::Gpu(_) => assert!(message.is_none()),
        }
        let mut called = false;
        assert!(matches!(
            Backend::select(BaChoice::Cpu, |_| called = true).unwrap(),
            Backend::Cpu
        ));
        assert!(!called);
    }
}
