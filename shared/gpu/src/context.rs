//! A headless wgpu device for native code (tests, CLI). On a machine without a GPU the Vulkan
//! backend finds Mesa's lavapipe ("llvmpipe"); `WGPU_BACKEND` / `WGPU_ADAPTER_NAME` override
//! the choice as in wgpu's own tools.

/// Errors creating a headless device.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    #[error("no wgpu adapter found (install a Vulkan driver, e.g. Debian mesa-vulkan-drivers + libvulkan1): {0}")]
    NoAdapter(#[from] wgpu::RequestAdapterError),
    #[error("the adapter refused a device: {0}")]
    NoDevice(#[from] wgpu::RequestDeviceError),
}

/// An adapter, device and queue without a window.
#[derive(Debug)]
pub struct GpuContext {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
}

impl GpuContext {
    /// Opens the default adapter (environment overrides honoured) with default limits.
    ///
    /// # Errors
    /// [`ContextError::NoAdapter`] when no backend offers an adapter, [`ContextError::NoDevice`]
    /// when the adapter cannot give a device with wgpu's default limits.
    pub async fn new_headless() -> Result<Self, ContextError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = wgpu::util::initialize_adapter_from_env_or_default(&instance, None).await?;
        Self::from_adapter(instance, adapter).await
    }

    /// Opens a hardware adapter (a discrete, integrated or virtual GPU), never a software one
    /// ([`is_software_adapter`]: lavapipe, llvmpipe, SwiftShader, WARP), or `None` when there
    /// is none: what a server's `--device auto` uses. Discrete GPUs come before integrated ones.
    /// `WGPU_BACKEND` restricts the backends searched.
    ///
    /// # Errors
    /// [`ContextError::NoDevice`] when the hardware adapter found refuses a device.
    pub async fn new_hardware() -> Result<Option<Self>, ContextError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
        let mut adapters: Vec<wgpu::Adapter> = instance
            .enumerate_adapters(backends)
            .await
            .into_iter()
            .filter(|a| !is_software_adapter(&a.get_info()))
            .collect();
        let rank = |t: wgpu::DeviceType| match t {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            _ => 2,
        };
        adapters.sort_by_key(|a| rank(a.get_info().device_type));
        match adapters.into_iter().next() {
            Some(adapter) => Ok(Some(Self::from_adapter(instance, adapter).await?)),
            None => Ok(None),
        }
    }

    /// A device with wgpu's default limits on `adapter`.
    ///
    /// # Errors
    /// [`ContextError::NoDevice`] when the adapter refuses it.
    pub async fn from_adapter(instance: wgpu::Instance, adapter: wgpu::Adapter) -> Result<Self, ContextError> {
        let (device, queue) = adapter.request_device(&wgpu::DeviceDescriptor::default()).await?;
        Ok(Self { instance, adapter, device, queue })
    }

    /// Whether this context runs on a software rasteriser ([`is_software_adapter`]).
    pub fn is_software(&self) -> bool {
        is_software_adapter(&self.adapter.get_info())
    }

    /// A one-line description of the adapter, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)`.
    pub fn adapter_summary(&self) -> String {
        let info = self.adapter.get_info();
        format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
    }
}

/// Whether an adapter is a software implementation on the CPU: wgpu's `DeviceType::Cpu`, or a
/// name of one (Mesa's lavapipe / llvmpipe, SwiftShader, Microsoft's WARP "Basic Render
/// Driver"), whatever type the driver reports.
pub fn is_software_adapter(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_ascii_lowercase();
    info.device_type == wgpu::DeviceType::Cpu
        || ["llvmpipe", "lavapipe", "swiftshader", "softpipe", "basic render driver"].iter().any(|s| name.contains(s))
}
