//! Choosing the process's renderer: `--backend auto|gpu|cpu` of the CLI and the service.
//!
//! `cpu` is the fast CPU renderer; `gpu` the wgpu renderer (one device per process,
//! [`crate::engine::render::gpu::GpuRenderer::shared`]) or an error saying why there is none;
//! `auto` the GPU when a hardware adapter exists, else the CPU, with the reason in
//! [`Selected::detail`] so callers can log it. A software adapter (Mesa's llvmpipe) counts as
//! none for `auto`: it emulates the GPU on the CPU cores and is slower than the CPU renderer;
//! `gpu` still takes it (that is how the GPU tests run in CI). Without the `gpu` feature, `auto` is the CPU and
//! `gpu` an error naming the missing feature.

use crate::engine::render::cpu::CpuRenderer;
use crate::engine::render::Renderer;
use std::sync::Arc;

/// The backend asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The GPU when a hardware adapter exists, else the CPU.
    #[default]
    Auto,
    Gpu,
    Cpu,
}

impl BackendChoice {
    pub fn as_str(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
        }
    }
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(BackendChoice::Auto),
            "gpu" => Ok(BackendChoice::Gpu),
            "cpu" => Ok(BackendChoice::Cpu),
            _ => Err(format!("unknown backend {s:?}; expected auto, gpu or cpu")),
        }
    }
}

/// The renderer chosen, and what to log about the choice.
#[derive(Clone)]
pub struct Selected {
    pub renderer: Arc<dyn Renderer>,
    /// The adapter (`gpu`), or why the CPU was taken (`auto` without an adapter).
    pub detail: String,
}

impl std::fmt::Debug for Selected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Selected")
            .field("renderer", &self.renderer.name())
            .field("detail", &self.detail)
            .finish()
    }
}

#[cfg(feature = "gpu")]
fn hardware_gpu() -> Result<(), String> {
    match crate::engine::render::gpu::context::probe()? {
        (name, true) => Err(format!(
            "only a software adapter, {name}, which is slower than the CPU renderer \
             (--backend gpu uses it anyway)"
        )),
        (_, false) => Ok(()),
    }
}

#[cfg(not(feature = "gpu"))]
fn hardware_gpu() -> Result<(), String> {
    open_gpu().map(|_| ())
}

#[cfg(feature = "gpu")]
fn open_gpu() -> Result<Selected, String> {
    let g = crate::engine::render::gpu::GpuRenderer::shared()?;
    let detail = format!("adapter {}", g.adapter());
    Ok(Selected {
        renderer: g,
        detail,
    })
}

#[cfg(not(feature = "gpu"))]
fn open_gpu() -> Result<Selected, String> {
    Err("this build has no GPU backend (built without the `gpu` feature)".into())
}

/// Opens the renderer for `choice`; the error (only for `gpu`) says why there is no GPU.
pub fn select(choice: BackendChoice) -> Result<Selected, String> {
    let cpu = |detail: String| Selected {
        renderer: Arc::new(CpuRenderer::new()),
        detail,
    };
    match choice {
        BackendChoice::Cpu => Ok(cpu("asked for".into())),
        BackendChoice::Gpu => open_gpu(),
        BackendChoice::Auto => Ok(hardware_gpu()
            .and_then(|()| open_gpu())
            .unwrap_or_else(|e| cpu(format!("no GPU: {e}")))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_selects() {
        for c in [BackendChoice::Auto, BackendChoice::Gpu, BackendChoice::Cpu] {
            assert_eq!(c.as_str().parse::<BackendChoice>(), Ok(c));
        }
        let e = "vulkan".parse::<BackendChoice>().unwrap_err();
        assert!(e.contains("auto, gpu or cpu"), "{e}");
        assert_eq!(select(BackendChoice::Cpu).unwrap().renderer.name(), "cpu");
        // auto never fails: the GPU, or the CPU with the reason.
        let a = select(BackendChoice::Auto).unwrap();
        assert!(["gpu", "cpu"].contains(&a.renderer.name()), "{a:?}");
        assert!(!a.detail.is_empty());
        // gpu gives the GPU or an error, never the CPU.
        if let Ok(g) = select(BackendChoice::Gpu) {
            assert_eq!(g.renderer.name(), "gpu");
        }
    }
}
