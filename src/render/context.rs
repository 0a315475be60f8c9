//! Choosing a backend and an adapter, and opening the device.

use std::fmt;
use std::str::FromStr;

use super::RenderError;
use super::shaders::MaterialBuffer;

/// Which graphics backend to render with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The first that works: a hardware adapter on any backend, else GL (llvmpipe through EGL),
    /// else Vulkan (lavapipe).
    #[default]
    Auto,
    /// Vulkan only.
    Vulkan,
    /// OpenGL / GLES through EGL only.
    Gl,
    /// Metal only.
    Metal,
    /// Direct3D 12 only.
    Dx12,
}

impl BackendChoice {
    /// Names accepted on the command line.
    pub const NAMES: &'static str = "auto, vulkan, gl, metal, dx12";

    fn backends(self) -> wgpu::Backends {
        match self {
            BackendChoice::Auto => wgpu::Backends::all(),
            BackendChoice::Vulkan => wgpu::Backends::VULKAN,
            BackendChoice::Gl => wgpu::Backends::GL,
            BackendChoice::Metal => wgpu::Backends::METAL,
            BackendChoice::Dx12 => wgpu::Backends::DX12,
        }
    }
}

impl fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Vulkan => "vulkan",
            BackendChoice::Gl => "gl",
            BackendChoice::Metal => "metal",
            BackendChoice::Dx12 => "dx12",
        })
    }
}

impl FromStr for BackendChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(BackendChoice::Auto),
            "vulkan" | "vk" => Ok(BackendChoice::Vulkan),
            "gl" | "gles" | "opengl" => Ok(BackendChoice::Gl),
            "metal" => Ok(BackendChoice::Metal),
            "dx12" | "d3d12" => Ok(BackendChoice::Dx12),
            other => Err(format!(
                "unknown backend '{other}' (known: {})",
                BackendChoice::NAMES
            )),
        }
    }
}

/// What synth needs to know about the adapter it renders with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterSummary {
    /// Adapter name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// Backend, e.g. `Vulkan`.
    pub backend: String,
    /// Device type, e.g. `Cpu`.
    pub device_type: String,
    /// Driver name and version.
    pub driver: String,
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {}, {})",
            self.name, self.backend, self.device_type, self.driver
        )
    }
}

/// An open device and its queue.
pub(crate) struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub summary: AdapterSummary,
    /// Whether samplers may filter anisotropically.
    pub anisotropic_filtering: bool,
    /// Where the object pass reads material parameters from: a storage buffer on lavapipe
    /// (Vulkan on a CPU; see [`super::shaders::object_module_for`]), else a uniform buffer.
    pub material_buffer: MaterialBuffer,
}

/// Ranks adapters: hardware first (Vulkan, Metal or DX12 before GL), then CPU rasterisers with
/// GL (llvmpipe) before Vulkan (lavapipe). Which rasteriser draws a frame is part of what its
/// bytes depend on, so this order is what keeps datasets made with `--backend auto` on a CPU
/// machine byte-identical across versions of synth. (It was chosen when lavapipe was the
/// slower of the two; since lavapipe reads material parameters from a storage buffer
/// ([`super::shaders::object_module_for`]) it runs the plain chair preset on about 15 % less
/// CPU time than llvmpipe: `--backend vulkan` is the faster choice there.) Anything else last.
fn adapter_rank(info: &wgpu::AdapterInfo) -> u32 {
    let type_rank = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let cpu = info.device_type == wgpu::DeviceType::Cpu;
    let backend_rank = match info.backend {
        wgpu::Backend::Gl if cpu => 0,
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 if cpu => 1,
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Gl => 1,
        _ => 2,
    };
    type_rank * 10 + backend_rank
}

/// Whether this operating system has Metal (Apple's).
const HAS_METAL: bool = cfg!(any(target_os = "macos", target_os = "ios"));
/// Whether this operating system has DX12 (Windows').
const HAS_DX12: bool = cfg!(target_os = "windows");

impl GpuContext {
    pub(crate) fn open(choice: BackendChoice) -> Result<Self, RenderError> {
        let native = match choice {
            BackendChoice::Metal => HAS_METAL,
            BackendChoice::Dx12 => HAS_DX12,
            _ => true,
        };
        if !native {
            // No driver to install would help: say so rather than suggest Mesa.
            return Err(RenderError::BackendUnavailable {
                backend: choice.to_string(),
                os: std::env::consts::OS,
            });
        }
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
        descriptor.backends = choice.backends();
        let instance = wgpu::Instance::new(descriptor);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(choice.backends()));
        adapters.sort_by_key(|a| adapter_rank(&a.get_info()));
        let mut last_error = None;
        for adapter in adapters {
            let info = adapter.get_info();
            // The adapter's own limits: the colour + 16-byte id targets exceed the default 32
            // colour-attachment bytes per sample, and big meshes need big buffers.
            let descriptor = wgpu::DeviceDescriptor {
                label: Some("synth"),
                required_features: wgpu::Features::empty(),
                required_limits: adapter.limits(),
                memory_hints: wgpu::MemoryHints::Performance,
                ..Default::default()
            };
            match pollster::block_on(adapter.request_device(&descriptor)) {
                Ok((device, queue)) => {
                    let summary = AdapterSummary {
                        name: info.name.clone(),
                        backend: format!("{:?}", info.backend),
                        device_type: format!("{:?}", info.device_type),
                        driver: format!("{} {}", info.driver, info.driver_info)
                            .trim()
                            .to_owned(),
                    };
                    let anisotropic_filtering = adapter
                        .get_downlevel_capabilities()
                        .flags
                        .contains(wgpu::DownlevelFlags::ANISOTROPIC_FILTERING);
                    let lavapipe = info.backend == wgpu::Backend::Vulkan
                        && info.device_type == wgpu::DeviceType::Cpu;
                    let material_buffer = if lavapipe {
                        MaterialBuffer::Storage
                    } else {
                        MaterialBuffer::Uniform
                    };
                    return Ok(Self {
                        device,
                        queue,
                        summary,
                        anisotropic_filtering,
                        material_buffer,
                    });
                }
                Err(err) => last_error = Some(format!("{}: {err}", info.name)),
            }
        }
        Err(RenderError::NoAdapter {
            backend: choice.to_string(),
            detail: last_error,
        })
    }
}
