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

    /// As [`GpuContext::for_mode`], but `auto` leaves out software adapters
    /// (for kernels whose CPU twin outruns llvmpipe); `require` still takes
    /// any adapter.
    pub fn for_mode_hardware(mode: GpuMode) -> Result<Option<GpuContext>, GpuError> {
        match mode {
            GpuMode::Auto => Ok(GpuContext::new().ok().filter(|c| !c.is_software())),
            m => GpuContext::for_mode(m),
        }
    }

    /// A CPU rasterizer such as llvmpipe (slower than jnd's CPU twins for
    /// some kernels).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// "name (device type, backend)", for logs and benchmark tables.
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.device_type, self.info.backend)
    }
}

/// The compute pipeline of entry point `entry` in WGSL `source`, its bind
/// group layout derived from the shader.
pub fn compute_pipeline(ctx: &GpuContext, entry: &str, source: &str) -> wgpu::ComputePipeline {
    let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(entry), source: wgpu::ShaderSource::Wgsl(source.into()) });
    ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: None,
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// Workgroups for `items` invocations of `workgroup` each, split over x and
/// y when more than 65 535 are needed: `(x, y, items per y step)`.
pub fn groups_2d(items: u32, workgroup: u32) -> (u32, u32, u32) {
    let groups = items.div_ceil(workgroup);
    let gx = groups.clamp(1, 65_535);
    (gx, groups.div_ceil(gx), gx * workgroup)
}

/// A read-only storage buffer holding `data` (zero-length bindings are
/// invalid, so empty data becomes 32 zero bytes).
pub fn storage_buffer(ctx: &GpuContext, label: &str, data: &[u8]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    let contents: &[u8] = if data.is_empty() { &[0u8; 32] } else { data };
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage: wgpu::BufferUsages::STORAGE })
}

/// A uniform buffer holding `data`.
pub fn uniform_buffer(ctx: &GpuContext, label: &str, data: &[u8]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: data, usage: wgpu::BufferUsages::UNIFORM })
}

/// One dispatch of `pipeline` over `groups` workgroups: `inputs` bound at
/// 0, 1, … of group 0, an output of `out_bytes` bound after them; returns
/// the output as f32 once the device is done.
pub fn dispatch_f32(
    ctx: &GpuContext,
    pipeline: &wgpu::ComputePipeline,
    label: &str,
    inputs: &[&wgpu::Buffer],
    out_bytes: u64,
    groups: (u32, u32),
) -> Result<Vec<f32>, GpuError> {
    let dev = &ctx.device;
    let out = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: out_bytes,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: out_bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut entries: Vec<wgpu::BindGroupEntry> =
        inputs.iter().enumerate().map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() }).collect();
    entries.push(wgpu::BindGroupEntry { binding: inputs.len() as u32, resource: out.as_entire_binding() });
    let layout = pipeline.get_bind_group_layout(0);
    let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout: &layout, entries: &entries });
    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes: None });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }
    enc.copy_buffer_to_buffer(&out, 0, &staging, 0, out_bytes);
    ctx.queue.submit([enc.finish()]);
    read_back(ctx, &staging)
}

/// Map a `MAP_READ` buffer, wait for the device, and copy it out as f32.
pub fn read_back(ctx: &GpuContext, staging: &wgpu::Buffer) -> Result<Vec<f32>, GpuError> {
    read_back_bytes(ctx, staging).map(|b| bytemuck::cast_slice::<u8, f32>(&b).to_vec())
}

/// Map a `MAP_READ` buffer, wait for the device, and copy its bytes out.
pub fn read_back_bytes(ctx: &GpuContext, staging: &wgpu::Buffer) -> Result<Vec<u8>, GpuError> {
    // map_async's callback fires during poll; waiting makes this synchronous.
    let (tx, rx) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Readback(e.to_string()))?;
    rx.recv().map_err(|e| GpuError::Readback(e.to_string()))?.map_err(|e| GpuError::Readback(e.to_string()))?;
    let out = {
        let view = staging.slice(..).get_mapped_range().map_err(|e| GpuError::Readback(format!("{e:?}")))?;
        view.to_vec()
    };
    staging.unmap();
    Ok(out)
}
