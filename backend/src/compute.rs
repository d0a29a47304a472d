//! Where the pipeline's GPU kernels run: `--device auto|cpu|gpu` of `serve`, `generate`,
//! `layout` and `texture` (one parser, one adapter policy).
//!
//! - `cpu`: the CPU references only.
//! - `auto` (the server's default): a hardware adapter when the machine has one
//!   ([`GpuContext::new_hardware`]), never a software rasteriser (lavapipe, llvmpipe,
//!   SwiftShader): on a machine without a GPU nothing changes.
//! - `gpu`: the adapter wgpu picks (`WGPU_ADAPTER_NAME` / `WGPU_BACKEND` honoured), a software
//!   one included: how the tests run the GPU path on lavapipe. No adapter at all is an error.

use std::sync::Arc;

use anyhow::{bail, Context};
use zeroscene_gpu::context::GpuContext;

/// What `--device gpu` says when there is no adapter.
pub const NO_ADAPTER_HINT: &str = "--device gpu: no usable GPU adapter (on a machine without a GPU install Mesa's lavapipe: apt-get install mesa-vulkan-drivers libvulkan1; or use --device cpu)";

/// The `--device` choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComputeDevice {
    /// A hardware GPU if there is one, else the CPU.
    Auto,
    Cpu,
    /// Whatever adapter wgpu finds, software ones included.
    Gpu,
}

impl ComputeDevice {
    /// Parses `--device`.
    ///
    /// # Errors
    /// Anything but `auto`, `cpu` or `gpu`.
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            _ => bail!("--device {s:?}: expected \"auto\", \"cpu\" or \"gpu\""),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
        }
    }

    /// Opens the GPU this choice asks for (`None`: run on the CPU) and says on stderr which
    /// adapter was taken, or why none (prefixed with `who`, e.g. `zeroscene serve`).
    ///
    /// # Errors
    /// `gpu` without any adapter or device; `auto` when the hardware adapter found refuses a
    /// device.
    pub fn open(self, who: &str) -> anyhow::Result<Option<Arc<GpuContext>>> {
        let gpu = match self {
            Self::Cpu => None,
            Self::Auto => pollster::block_on(GpuContext::new_hardware())
                .context("--device auto: the GPU adapter found refused a device (use --device cpu)")?,
            Self::Gpu => Some(pollster::block_on(GpuContext::new_headless()).context(NO_ADAPTER_HINT)?),
        };
        match &gpu {
            Some(g) => eprintln!("{who}: --device {}: GPU kernels on {}{}", self.name(), g.adapter_summary(), if g.is_software() { " (a software adapter, asked for explicitly)" } else { "" }),
            None if self == Self::Auto => eprintln!("{who}: --device auto: no hardware GPU adapter (software adapters are not used unless --device gpu), running on the CPU"),
            None => eprintln!("{who}: --device cpu: running on the CPU"),
        }
        Ok(gpu.map(Arc::new))
    }
}
