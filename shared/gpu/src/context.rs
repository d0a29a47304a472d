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
        let (device, queue) = adapter.request_device(&wgpu::DeviceDescriptor::default()).await?;
        Ok(Self { instance, adapter, device, queue })
    }

    /// A one-line description of the adapter, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)`.
    pub fn adapter_summary(&self) -> String {
        let info = self.adapter.get_info();
        format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
    }
}
