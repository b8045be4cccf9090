//! GPU device: adapter choice, the limits and features we request, the capability report
//! (`huprior3r info`), and the error plumbing that turns wgpu validation errors into values.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::kernel::Kernel;

pub use crate::kernel::Tuning;

/// How to pick and configure the device. Fields left `None` take the defaults: the first adapter
/// in the order `huprior3r info` lists, and the tuning its device type suggests. The library never
/// reads the environment; the CLI maps `HUPRIOR3R_ADAPTER` / `HUPRIOR3R_TUNING` onto these fields.
#[derive(Clone, Debug, Default)]
pub struct DeviceOptions {
    /// An adapter index (as `huprior3r info` lists them) or a case-insensitive substring of its name.
    pub adapter: Option<String>,
    /// Force a kernel tuning instead of choosing it from the adapter's device type.
    pub tuning: Option<Tuning>,
    /// Plan as if `max_storage_buffer_binding_size` were this small (tests of the split planner).
    pub binding_limit: Option<u64>,
    /// Where measured kernel-variant choices are kept between runs (a directory; the file in it
    /// is named after the device key, [`crate::choices::device_key`]). `None`: choices live only as
    /// long as the device.
    pub tuning_cache: Option<std::path::PathBuf>,
    /// Measure kernel variants the first time a graph needs a choice the cache does not hold
    /// (on by default in the CLI). Off: ops without a cached choice use their default variant.
    pub autotune: bool,
    /// The wgpu backend to open adapters on; `None`: every backend of [`Backend::DEFAULT`] this
    /// build has (Vulkan, Metal, DX12; GL only when asked for).
    pub backend: Option<Backend>,
}

/// A wgpu backend. Which ones a build has depends on its platform (wgpu compiles Vulkan on Linux
/// and Windows, Metal on Apple, DX12 on Windows, GL where EGL / WGL exist): [`Backend::compiled`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    /// Vulkan (Linux, Windows, Android; lavapipe for headless runs).
    Vulkan,
    /// Metal (macOS, iOS).
    Metal,
    /// Direct3D 12 (Windows).
    Dx12,
    /// OpenGL ES 3.1+ / WebGL (compute shaders; opened only on request, see [`Device::new`]).
    Gl,
}

impl Backend {
    /// The backends tried when none is asked for, in the order [`list_adapters`] ranks ties.
    pub const DEFAULT: [Backend; 3] = [Backend::Vulkan, Backend::Metal, Backend::Dx12];
    /// Every backend, for listings.
    pub const ALL: [Backend; 4] = [Backend::Vulkan, Backend::Metal, Backend::Dx12, Backend::Gl];

    /// `vulkan`, `metal`, `dx12` (or `d3d12`), `gl` (or `gles`, `opengl`), any case.
    pub fn parse(s: &str) -> Result<Backend> {
        match s.to_ascii_lowercase().as_str() {
            "vulkan" | "vk" => Ok(Backend::Vulkan),
            "metal" | "mtl" => Ok(Backend::Metal),
            "dx12" | "d3d12" => Ok(Backend::Dx12),
            "gl" | "gles" | "opengl" => Ok(Backend::Gl),
            other => Err(Error::input(
                "backend",
                format!("unknown backend `{other}` (expected vulkan, metal, dx12 or gl)"),
            )),
        }
    }

    /// The name [`Backend::parse`] reads back.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Vulkan => "vulkan",
            Backend::Metal => "metal",
            Backend::Dx12 => "dx12",
            Backend::Gl => "gl",
        }
    }

    fn wgpu(self) -> wgpu::Backends {
        match self {
            Backend::Vulkan => wgpu::Backends::VULKAN,
            Backend::Metal => wgpu::Backends::METAL,
            Backend::Dx12 => wgpu::Backends::DX12,
            Backend::Gl => wgpu::Backends::GL,
        }
    }

    /// The backend of an adapter.
    pub fn of(b: wgpu::Backend) -> Option<Backend> {
        match b {
            wgpu::Backend::Vulkan => Some(Backend::Vulkan),
            wgpu::Backend::Metal => Some(Backend::Metal),
            wgpu::Backend::Dx12 => Some(Backend::Dx12),
            wgpu::Backend::Gl => Some(Backend::Gl),
            _ => None,
        }
    }

    /// Whether this build of wgpu has the backend (it depends on the target platform).
    pub fn compiled(self) -> bool {
        wgpu::Instance::enabled_backend_features().contains(self.wgpu())
    }
}

/// How a binding at index ≥ 1 is bound: a storage buffer (read-only or the read-write output)
/// or a sampled 2-D float texture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BindKind {
    /// `var<storage, read>` (`true`) or `var<storage, read_write>` (`false`).
    Storage {
        /// Read-only.
        read_only: bool,
    },
    /// `texture_2d<f32>`, read with `textureLoad`.
    Texture,
}

/// A pipeline's cache key: the kernel variant and how each binding ≥ 1 is bound.
pub(crate) type PipelineKey = (Kernel, Vec<BindKind>);

/// A compiled pipeline and the layout its bind groups are created with.
pub type Pipeline = (wgpu::ComputePipeline, wgpu::BindGroupLayout);

static NEXT_DEVICE_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

struct Inner {
    /// Unique per `Device::new` in this process (wgpu resource ids are not unique across
    /// instances, so they cannot tell devices apart).
    id: u64,
    adapter: wgpu::Adapter,
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    features: wgpu::Features,
    tuning: Tuning,
    binding_limit: u64,
    uncaptured: Arc<Mutex<Vec<String>>>,
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    pipelines: Mutex<HashMap<PipelineKey, Pipeline>>,
    /// Measured kernel-variant choices (loaded from, and saved to, `tuning_cache`).
    choices: Mutex<Arc<crate::choices::Choices>>,
    tuning_cache: Option<std::path::PathBuf>,
    autotune: bool,
}

/// An open GPU device. Cheap to clone (shared handle).
#[derive(Clone)]
pub struct Device {
    inner: Arc<Inner>,
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// The wgpu backends of a choice: the one asked for (an error naming the platform when this build
/// lacks it), else the compiled ones of [`Backend::DEFAULT`].
fn backends(choice: Option<Backend>) -> Result<wgpu::Backends> {
    match choice {
        Some(b) if !b.compiled() => {
            let have: Vec<&str> = Backend::ALL.iter().filter(|b| b.compiled()).map(|b| b.name()).collect();
            let why = match b {
                Backend::Metal => "Metal exists on macOS and iOS only",
                Backend::Dx12 => "DX12 exists on Windows only",
                Backend::Vulkan => "Vulkan on Apple platforms needs MoltenVK, which this build does not use",
                Backend::Gl => "this build was made without wgpu's GL backend",
            };
            Err(Error::NoAdapter {
                detail: format!(
                    " on backend {}: this build for {} has {} ({why})",
                    b.name(),
                    std::env::consts::OS,
                    have.join(", ")
                ),
            })
        }
        Some(b) => Ok(b.wgpu()),
        None => Ok(Backend::DEFAULT
            .iter()
            .filter(|b| b.compiled())
            .fold(wgpu::Backends::empty(), |acc, b| acc | b.wgpu())),
    }
}

fn instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    wgpu::Instance::new(desc)
}

/// Rank of a backend among adapters of one device type: the native API of the platform first.
fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Vulkan => 1,
        _ => 2,
    }
}

fn adapters(choice: Option<Backend>) -> Result<Vec<wgpu::Adapter>> {
    let b = backends(choice)?;
    let inst = instance(b);
    let mut ads: Vec<wgpu::Adapter> = pollster::block_on(inst.enumerate_adapters(b));
    ads.sort_by_key(|a| {
        let i = a.get_info();
        (type_rank(i.device_type), backend_rank(i.backend))
    });
    Ok(ads)
}

/// Every adapter the default backends report, in preference order (discrete > integrated > CPU,
/// then the platform's native API).
pub fn list_adapters() -> Vec<wgpu::AdapterInfo> {
    list_adapters_on(None).unwrap_or_default()
}

/// [`list_adapters`] on one backend (`None`: the default ones); an error when this build lacks it.
pub fn list_adapters_on(backend: Option<Backend>) -> Result<Vec<wgpu::AdapterInfo>> {
    Ok(adapters(backend)?.iter().map(|a| a.get_info()).collect())
}

/// Why an adapter cannot run the engine's kernels, if it cannot: they need compute shaders (on
/// the GL backend, OpenGL ES 3.1), 256 invocations per workgroup, 4 storage buffers per stage
/// (the most any kernel binds) and storage buffers readable as textures are sampled.
fn unusable(adapter: &wgpu::Adapter) -> Option<String> {
    const NEEDED_STORAGE: u32 = 4;
    const NEEDED_INVOCATIONS: u32 = 256;
    let down = adapter.get_downlevel_capabilities();
    let limits = adapter.limits();
    let gl_hint = if adapter.get_info().backend == wgpu::Backend::Gl {
        " (the GL backend needs OpenGL ES 3.1 compute shaders)"
    } else {
        ""
    };
    if !down.flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
        return Some(format!("it has no compute shaders{gl_hint}"));
    }
    if limits.max_compute_invocations_per_workgroup < NEEDED_INVOCATIONS {
        return Some(format!(
            "it allows {} compute invocations per workgroup (the kernels use {NEEDED_INVOCATIONS}){gl_hint}",
            limits.max_compute_invocations_per_workgroup
        ));
    }
    if limits.max_storage_buffers_per_shader_stage < NEEDED_STORAGE {
        return Some(format!(
            "it allows {} storage buffers per shader stage (the kernels bind up to {NEEDED_STORAGE}){gl_hint}",
            limits.max_storage_buffers_per_shader_stage
        ));
    }
    None
}

impl Device {
    /// Opens the preferred adapter (or the one `opts.adapter` names).
    pub fn new(opts: &DeviceOptions) -> Result<Device> {
        let mut ads = adapters(opts.backend)?;
        if ads.is_empty() {
            return Err(Error::NoAdapter {
                detail: match opts.backend {
                    Some(b) => format!(" (backend {} reported no adapter)", b.name()),
                    None => " (the Vulkan loader reported no adapter)".into(),
                },
            });
        }
        let adapter = match &opts.adapter {
            None => ads.swap_remove(0),
            Some(sel) => {
                let idx = if let Ok(i) = sel.parse::<usize>() {
                    (i < ads.len()).then_some(i)
                } else {
                    let s = sel.to_ascii_lowercase();
                    ads.iter()
                        .position(|a| a.get_info().name.to_ascii_lowercase().contains(&s))
                };
                match idx {
                    Some(i) => ads.swap_remove(i),
                    None => {
                        let names: Vec<String> = ads.iter().map(|a| a.get_info().name).collect();
                        return Err(Error::NoAdapter {
                            detail: format!(" matching `{sel}` (available: {})", names.join(", ")),
                        });
                    }
                }
            }
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        if let Some(why) = unusable(&adapter) {
            return Err(Error::NoAdapter {
                detail: format!(
                    " that can run the kernels: {} ({:?}) is refused because {why}",
                    info.name, info.backend
                ),
            });
        }
        // Only the features we use, and only where the adapter has them.
        let wanted = wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
            | wgpu::Features::SHADER_F16
            | wgpu::Features::SUBGROUP;
        let features = adapter.features() & wanted;
        let desc = wgpu::DeviceDescriptor {
            label: Some("huprior3r"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&desc)).map_err(|e| Error::DeviceRequest(e.to_string()))?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap().push(e.to_string());
        }));
        let tuning = opts.tuning.unwrap_or(match info.device_type {
            wgpu::DeviceType::Cpu => Tuning::Lavapipe,
            _ => Tuning::Gpu,
        });
        let hw_binding = limits.max_storage_buffer_binding_size as u64;
        let binding_limit = opts.binding_limit.map_or(hw_binding, |b| b.min(hw_binding));
        let key = crate::choices::device_key(&info, tuning.name());
        let choices = match &opts.tuning_cache {
            Some(dir) => crate::choices::Choices::load(dir, &key)?,
            None => crate::choices::Choices::new(&key),
        };
        Ok(Device {
            inner: Arc::new(Inner {
                id: NEXT_DEVICE_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
                adapter,
                device,
                queue,
                info,
                limits,
                features,
                tuning,
                binding_limit,
                uncaptured,
                modules: Mutex::new(HashMap::new()),
                pipelines: Mutex::new(HashMap::new()),
                choices: Mutex::new(Arc::new(choices)),
                tuning_cache: opts.tuning_cache.clone(),
                autotune: opts.autotune,
            }),
        })
    }

    /// This device's identity within the process.
    pub fn id(&self) -> u64 {
        self.inner.id
    }

    /// The wgpu device, for creating resources.
    pub fn wgpu(&self) -> &wgpu::Device {
        &self.inner.device
    }
    /// The device's one queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.inner.queue
    }
    /// The adapter the device was opened on.
    pub fn adapter(&self) -> &wgpu::Adapter {
        &self.inner.adapter
    }
    /// The adapter's name, type, driver and backend.
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.inner.info
    }
    /// The limits the device was opened with (all the adapter has).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.inner.limits
    }
    /// The optional features enabled: those of timestamps, f16 and subgroups the adapter has.
    pub fn features(&self) -> wgpu::Features {
        self.inner.features
    }
    /// The kernel tuning the ops launch with.
    pub fn tuning(&self) -> Tuning {
        self.inner.tuning
    }
    /// The largest storage binding the planner may create (the device limit, or a lower test override).
    pub fn binding_limit(&self) -> u64 {
        self.inner.binding_limit
    }
    /// Required alignment of storage binding offsets, in bytes.
    pub fn storage_alignment(&self) -> u64 {
        self.inner.limits.min_storage_buffer_offset_alignment as u64
    }
    /// Required alignment of uniform binding offsets, in bytes.
    pub fn uniform_alignment(&self) -> u64 {
        self.inner.limits.min_uniform_buffer_offset_alignment as u64
    }
    /// The largest buffer the device can create, in bytes.
    pub fn max_buffer_size(&self) -> u64 {
        self.inner.limits.max_buffer_size
    }
    /// The kernel-variant choices made so far (measured now or loaded from the cache).
    pub fn choices(&self) -> Arc<crate::choices::Choices> {
        self.inner.choices.lock().unwrap().clone()
    }
    /// Records measured choices and writes them to the tuning cache, if there is one (atomically:
    /// a temporary file renamed over the old one).
    pub fn set_choices(&self, c: crate::choices::Choices) -> Result<()> {
        if let Some(dir) = &self.inner.tuning_cache {
            c.save(dir)?;
        }
        *self.inner.choices.lock().unwrap() = Arc::new(c);
        Ok(())
    }
    /// The file the kernel-variant choices are kept in, when there is a tuning cache.
    pub fn tuning_cache_file(&self) -> Option<std::path::PathBuf> {
        let dir = self.inner.tuning_cache.as_ref()?;
        Some(crate::choices::Choices::path(dir, &self.choices().device))
    }
    /// Whether graphs measure missing kernel-variant choices when they are compiled.
    pub fn autotune(&self) -> bool {
        self.inner.autotune
    }
    /// The largest 2-D texture side.
    pub fn max_texture_dim(&self) -> u32 {
        self.inner.limits.max_texture_dimension_2d
    }
    /// Whether timestamp queries are enabled (GPU-timed profiles).
    pub fn has_timestamps(&self) -> bool {
        self.inner.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Blocks until all submitted work is done. Call from one thread only (docs/engine.md §9.5: wgpu-core
    /// 30.0.2 asserts when several threads wait with timeouts on long lavapipe kernels).
    pub fn wait(&self) -> Result<()> {
        self.inner
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map_err(|e| Error::Gpu {
                during: "wait".into(),
                msg: e.to_string(),
            })?;
        self.take_uncaptured("wait")
    }

    /// Runs `f` inside a validation + out-of-memory error scope and returns what it caught as an error.
    pub fn scoped<T>(&self, during: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.inner.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.inner.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(val.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = v.or(o) {
            return Err(Error::Gpu {
                during: during.to_string(),
                msg: e.to_string(),
            });
        }
        self.take_uncaptured(during)?;
        Ok(out)
    }

    fn take_uncaptured(&self, during: &str) -> Result<()> {
        let mut errs = self.inner.uncaptured.lock().unwrap();
        if errs.is_empty() {
            Ok(())
        } else {
            let msg = errs.join("; ");
            errs.clear();
            Err(Error::Gpu {
                during: during.to_string(),
                msg,
            })
        }
    }

    /// The compute pipeline of `kernel` for a bind group of the uniform params at binding 0 and
    /// `kinds` at 1.., with its layout. Compiled once per device; the flag says whether this call
    /// compiled it.
    pub fn pipeline(&self, kernel: &Kernel, kinds: &[BindKind]) -> Result<(Pipeline, bool)> {
        let key = (kernel.clone(), kinds.to_vec());
        if let Some(p) = self.inner.pipelines.lock().unwrap().get(&key) {
            return Ok((p.clone(), false));
        }
        let dev = &self.inner.device;
        let module = {
            let mut modules = self.inner.modules.lock().unwrap();
            match modules.get(kernel.family.name) {
                Some(m) => m.clone(),
                None => {
                    let src = kernel.source();
                    let m = self.scoped(&format!("compiling shader `{}`", kernel.family.name), || {
                        dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                            label: Some(kernel.family.name),
                            source: wgpu::ShaderSource::Wgsl(src.into()),
                        })
                    })?;
                    modules.insert(kernel.family.name, m.clone());
                    m
                }
            }
        };
        let buffer_entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries = vec![buffer_entry(0, wgpu::BufferBindingType::Uniform)];
        for (i, &kind) in kinds.iter().enumerate() {
            let binding = i as u32 + 1;
            entries.push(match kind {
                BindKind::Storage { read_only } => {
                    buffer_entry(binding, wgpu::BufferBindingType::Storage { read_only })
                }
                BindKind::Texture => wgpu::BindGroupLayoutEntry {
                    binding,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
            });
        }
        let label = kernel.label();
        let made = self.scoped(&format!("creating pipeline `{label}`"), || {
            let bgl = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&label),
                entries: &entries,
            });
            let layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&label),
                bind_group_layouts: &[Some(&bgl)],
                immediate_size: 0,
            });
            let constants: Vec<(&str, f64)> = kernel.constants.iter().map(|(n, v)| (*n, *v as f64)).collect();
            let pipe = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&label),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(kernel.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
            (pipe, bgl)
        })?;
        self.inner.pipelines.lock().unwrap().insert(key, made.clone());
        Ok((made, true))
    }

    /// The adapter report printed by `huprior3r info`.
    pub fn report(&self) -> String {
        let i = &self.inner.info;
        let l = &self.inner.limits;
        let f = self.inner.features;
        let mut s = String::new();
        use std::fmt::Write;
        let _ = writeln!(s, "adapter:      {}", i.name);
        let _ = writeln!(s, "backend:      {:?}", i.backend);
        let _ = writeln!(s, "device type:  {:?}", i.device_type);
        let _ = writeln!(s, "driver:       {} ({})", i.driver, i.driver_info);
        let _ = writeln!(s, "vendor/device: {:#06x}/{:#06x}", i.vendor, i.device);
        let _ = writeln!(s, "tuning:       {}", self.inner.tuning.name());
        let _ = writeln!(
            s,
            "features:     shader-f16={} timestamp-query={} timestamps-inside-passes={}",
            f.contains(wgpu::Features::SHADER_F16),
            f.contains(wgpu::Features::TIMESTAMP_QUERY),
            f.contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES)
        );
        let adapter_f = self.inner.adapter.features();
        let _ = writeln!(
            s,
            "adapter also: subgroup={} pipeline-statistics={}",
            adapter_f.contains(wgpu::Features::SUBGROUP),
            adapter_f.contains(wgpu::Features::PIPELINE_STATISTICS_QUERY)
        );
        let _ = writeln!(s, "limits:");
        let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
        let _ = writeln!(
            s,
            "  max_storage_buffer_binding_size   {} ({:.1} MiB){}",
            l.max_storage_buffer_binding_size,
            mib(l.max_storage_buffer_binding_size),
            if self.inner.binding_limit < l.max_storage_buffer_binding_size {
                format!(", planner limited to {}", self.inner.binding_limit)
            } else {
                String::new()
            }
        );
        let _ = writeln!(
            s,
            "  max_buffer_size                   {} ({:.1} MiB)",
            l.max_buffer_size,
            mib(l.max_buffer_size)
        );
        let _ = writeln!(
            s,
            "  max_storage_buffers_per_shader_stage {}",
            l.max_storage_buffers_per_shader_stage
        );
        let _ = writeln!(
            s,
            "  max_uniform_buffer_binding_size   {}",
            l.max_uniform_buffer_binding_size
        );
        let _ = writeln!(
            s,
            "  min_storage_buffer_offset_alignment {}",
            l.min_storage_buffer_offset_alignment
        );
        let _ = writeln!(
            s,
            "  min_uniform_buffer_offset_alignment {}",
            l.min_uniform_buffer_offset_alignment
        );
        let _ = writeln!(
            s,
            "  max_compute_workgroup_storage_size {}",
            l.max_compute_workgroup_storage_size
        );
        let _ = writeln!(
            s,
            "  max_compute_invocations_per_workgroup {}",
            l.max_compute_invocations_per_workgroup
        );
        let _ = writeln!(
            s,
            "  max_compute_workgroup_size        {}x{}x{}",
            l.max_compute_workgroup_size_x, l.max_compute_workgroup_size_y, l.max_compute_workgroup_size_z
        );
        let _ = writeln!(
            s,
            "  max_compute_workgroups_per_dimension {}",
            l.max_compute_workgroups_per_dimension
        );
        if f.contains(wgpu::Features::TIMESTAMP_QUERY) {
            let _ = writeln!(
                s,
                "  timestamp period                  {} ns",
                self.inner.queue.get_timestamp_period()
            );
        }
        s
    }
}
