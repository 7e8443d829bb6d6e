//! Headless wgpu device selection.
//!
//! `gpu = "auto" | "off" | "require"`: `auto` takes any adapter wgpu finds
//! (a real GPU, or Mesa's llvmpipe CPU Vulkan driver) and falls back to the
//! CPU path when there is none; `off` never opens a device; `require` fails
//! when no adapter exists. Only Vulkan is compiled in (the backend on the
//! Linux machines jnd targets).

use std::fmt;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GpuMode {
    Auto,
    Off,
    Require,
}

impl GpuMode {
    pub fn parse(s: &str) -> Option<GpuMode> {
        match s {
            "auto" => Some(GpuMode::Auto),
            "off" => Some(GpuMode::Off),
            "require" => Some(GpuMode::Require),
            _ => None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found (install a Vulkan driver, e.g. `apt-get install mesa-vulkan-drivers`, or set gpu = \"off\"): {0}")]
    NoAdapter(String),
    #[error("could not open the GPU device: {0}")]
    Device(String),
    #[error("GPU buffer of {bytes} bytes exceeds the device limit of {limit} bytes")]
    TooLarge { bytes: u64, limit: u64 },
    #[error("GPU readback failed: {0}")]
    Readback(String),
}

/// An opened device and its queue.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

impl fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "GpuContext({})", self.describe())
    }
}

impl GpuContext {
    /// Open the first adapter wgpu offers, with the adapter's own limits.
    pub fn new() -> Result<GpuContext, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::VULKAN,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let limits = adapter.limits();
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("jnd"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        Ok(GpuContext { device, queue, info, limits })
    }

    /// Resolve a configured mode: `Ok(None)` means "use the CPU path".
    pub fn for_mode(mode: GpuMode) -> Result<Option<GpuContext>, GpuError> {
        match mode {
            GpuMode::Off => Ok(None),
            GpuMode::Auto => Ok(GpuContext::new().ok()),
            GpuMode::Require => GpuContext::new().map(Some),
        }
    }

    /// "name (device type, backend)", for logs and benchmark tables.
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.device_type, self.info.backend)
    }
}

/// Map a `MAP_READ` buffer, wait for the device, and copy it out as f32.
pub fn read_back(ctx: &GpuContext, staging: &wgpu::Buffer) -> Result<Vec<f32>, GpuError> {
    // map_async's callback fires during poll; waiting makes this synchronous.
    let (tx, rx) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Readback(e.to_string()))?;
    rx.recv().map_err(|e| GpuError::Readback(e.to_string()))?.map_err(|e| GpuError::Readback(e.to_string()))?;
    let out = {
        let view = staging.slice(..).get_mapped_range().map_err(|e| GpuError::Readback(format!("{e:?}")))?;
        bytemuck::cast_slice::<u8, f32>(&view).to_vec()
    };
    staging.unmap();
    Ok(out)
}
