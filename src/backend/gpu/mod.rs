//! The wgpu/WGSL GPU backend.
//!
//! The diagonal modal equations of all cases are advanced by one compute
//! shader, `shaders/modal_step.wgsl`, with the exact per-mode step computed in
//! f64 on the CPU ([`crate::discretize`]), converted to the working precision
//! and uploaded once per batch. States stay on the device across chunks; per
//! chunk only the input samples go up and the reduced output channels come back.
//!
//! Dispatch design (see the shader for details): one workgroup per case, the
//! workgroup's invocations sharing the case's modes (`ceil(N / WG)` each, in
//! registers), the chunk's time loop inside the shader, modal forces formed
//! from the shapes on the device, and each step's outputs reduced over modes
//! with subgroup operations (when the adapter has them) and workgroup memory.
//!
//! * [`Precision::F64`] needs an adapter with `SHADER_F64`; [`Precision::F32`]
//!   runs everywhere and keeps the state update in increment form.
//! * Batches too large for the adapter's buffer limits are split ([`plan`]).
//! * Device loss, out-of-memory and validation errors become [`Error::Gpu`].

mod batch;
pub mod contract;
pub mod plan;
pub mod shader;

use std::fmt::Write as _;
use std::sync::{Arc, Mutex};

pub use self::plan::estimate_bytes;
use self::shader::ShaderVariant;
use crate::backend::{Backend, BackendInfo, Batch, BatchSpec, Precision};
use crate::error::{Error, Result};

/// How to get a GPU adapter when there is none: appended to every "no adapter" message.
pub const HOW_TO_GET_AN_ADAPTER: &str = "install a Vulkan driver for your GPU, or Mesa's software Vulkan driver \
     (lavapipe; Debian/Ubuntu package mesa-vulkan-drivers, Fedora mesa-vulkan-drivers), or use --backend cpu";

/// Loop iterations llvmpipe lets one shader invocation run before it leaves the loop.
pub const LLVMPIPE_LOOP_LIMIT: u64 = 65535;

/// Device memory above which a batch's [`Batch::notes`] give its estimate.
pub const NOTE_ESTIMATE_ABOVE_BYTES: u64 = 256 << 20;

/// The wgpu/WGSL backend on one adapter. Clones share the device.
#[derive(Clone)]
pub struct GpuBackend {
    ctx: Arc<Context>,
    /// Test and diagnostic knob: the largest buffer binding the batch planner may use.
    max_binding_override: Option<u64>,
    /// Whether batches reduce with subgroup operations (the device has them and they are not turned off).
    use_subgroups: bool,
    /// Test and diagnostic knob: steps per dispatch instead of the automatic choice.
    steps_per_dispatch: Option<usize>,
}

/// What batches share with their backend: the device and its failure record.
pub(crate) struct Context {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) info: wgpu::AdapterInfo,
    pub(crate) limits: wgpu::Limits,
    pub(crate) precision: Precision,
    /// The first device loss or uncaptured error, reported by the next call.
    pub(crate) failure: Arc<Mutex<Option<String>>>,
    pub(crate) layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    /// Compiled variants (a batch or two each: a linear search is enough).
    pipelines: Mutex<Vec<(ShaderVariant, Arc<wgpu::ComputePipeline>)>>,
}

impl Context {
    /// Whether the driver is Mesa's llvmpipe (lavapipe), which caps loop iterations per invocation.
    pub(crate) fn is_llvmpipe(&self) -> bool {
        let i = &self.info;
        [&i.name, &i.driver, &i.driver_info]
            .iter()
            .any(|s| s.to_lowercase().contains("llvmpipe"))
    }

    /// `Err(Error::Gpu)` if the device was lost or an operation failed since the last check.
    pub(crate) fn check(&self) -> Result<()> {
        match self.failure.lock().map(|f| f.clone()) {
            Ok(None) => Ok(()),
            Ok(Some(what)) => Err(Error::Gpu(format!("{} on {}", what, self.info.name))),
            Err(_) => Err(Error::Gpu(
                "the GPU failure record was poisoned by a panic".into(),
            )),
        }
    }

    /// The compute pipeline of `variant`, compiled once per backend.
    pub(crate) fn pipeline(&self, variant: &ShaderVariant) -> Result<Arc<wgpu::ComputePipeline>> {
        let mut cache = self
            .pipelines
            .lock()
            .map_err(|_| Error::Gpu("the pipeline cache was poisoned by a panic".into()))?;
        if let Some((_, p)) = cache.iter().find(|(v, _)| v == variant) {
            return Ok(p.clone());
        }
        let source = shader::specialise(variant);
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("modal_step.wgsl"),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("modal_step"),
                layout: Some(&self.pipeline_layout),
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!(
                "shaders/modal_step.wgsl ({variant:?}) does not compile: {e}"
            )));
        }
        let pipeline = Arc::new(pipeline);
        cache.push((*variant, pipeline.clone()));
        Ok(pipeline)
    }
}

/// A wgpu instance on every backend compiled in (Vulkan, Metal, DX12), honouring `WGPU_BACKEND` and friends.
fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

/// Every adapter wgpu can see, best first: discrete, integrated, virtual, other, software.
fn adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut list = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    list.sort_by_key(|a| device_rank(a.get_info().device_type));
    list
}

fn device_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// One line naming an adapter: name, backend, type, driver.
fn adapter_line(info: &wgpu::AdapterInfo) -> String {
    let driver = [info.driver.as_str(), info.driver_info.as_str()]
        .iter()
        .filter(|s| !s.is_empty())
        .copied()
        .collect::<Vec<_>>()
        .join(" ");
    format!(
        "{} ({:?}, {:?}{})",
        info.name,
        info.backend,
        info.device_type,
        if driver.is_empty() {
            String::new()
        } else {
            format!(", driver {driver}")
        }
    )
}

/// Checks that an adapter with `features` can run `precision`: f64 needs `SHADER_F64`.
///
/// The error is [`Error::GpuUnavailable`] (exit status 2) and says what is missing and what to do.
pub fn check_features(adapter: &str, features: wgpu::Features, precision: Precision) -> Result<()> {
    if precision == Precision::F64 && !features.contains(wgpu::Features::SHADER_F64) {
        return Err(Error::GpuUnavailable(format!(
            "GPU adapter {adapter} lacks 64-bit float shaders (wgpu feature SHADER_F64, Vulkan shaderFloat64), \
             needed for --precision f64; use --precision f32 on this adapter, another adapter that has f64 \
             (Mesa's lavapipe, package mesa-vulkan-drivers, has it), or --backend cpu"
        )));
    }
    Ok(())
}

/// Picks the adapter for `precision`: the first whose name contains `hint` (case-insensitive) or,
/// without a hint, the best one that supports `precision`.
fn pick_adapter(
    instance: &wgpu::Instance,
    precision: Precision,
    hint: Option<&str>,
) -> Result<wgpu::Adapter> {
    let all = adapters(instance);
    if all.is_empty() {
        return Err(Error::GpuUnavailable(format!(
            "no GPU adapter found; {HOW_TO_GET_AN_ADAPTER}"
        )));
    }
    let names = || {
        all.iter()
            .map(|a| adapter_line(&a.get_info()))
            .collect::<Vec<_>>()
            .join("; ")
    };
    if let Some(hint) = hint {
        let want = hint.to_lowercase();
        let adapter = all
            .iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&want))
            .ok_or_else(|| {
                Error::GpuUnavailable(format!(
                    "no GPU adapter matches {hint:?}; adapters found: {}",
                    names()
                ))
            })?;
        check_features(
            &adapter_line(&adapter.get_info()),
            adapter.features(),
            precision,
        )?;
        return Ok(adapter.clone());
    }
    match all
        .iter()
        .find(|a| check_features("", a.features(), precision).is_ok())
    {
        Some(a) => Ok(a.clone()),
        None => check_features(&names(), all[0].features(), precision).map(|()| all[0].clone()),
    }
}

impl GpuBackend {
    /// Opens a device on the adapter whose name contains `adapter_hint` (or the best adapter for
    /// `precision`). Errors: [`Error::GpuUnavailable`] when there is no adapter or it lacks f64.
    pub fn new(precision: Precision, adapter_hint: Option<&str>) -> Result<Self> {
        let instance = instance();
        let adapter = pick_adapter(&instance, precision, adapter_hint)?;
        Self::on_adapter(&adapter, precision)
    }

    /// Opens a device on `adapter`.
    pub(crate) fn on_adapter(adapter: &wgpu::Adapter, precision: Precision) -> Result<Self> {
        let info = adapter.get_info();
        let features = adapter.features();
        check_features(&adapter_line(&info), features, precision)?;
        let mut required = wgpu::Features::empty();
        if precision == Precision::F64 {
            required |= wgpu::Features::SHADER_F64;
        }
        if features.contains(wgpu::Features::SUBGROUP) {
            required |= wgpu::Features::SUBGROUP;
        }
        // Ask for everything the adapter offers: larger buffers mean fewer sub-batches.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("mmcsim"),
            required_features: required,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            Error::GpuUnavailable(format!(
                "cannot open GPU adapter {}: {e}",
                adapter_line(&info)
            ))
        })?;

        // wgpu's default handler panics on an uncaptured error; record it instead and report it
        // as Error::Gpu from the next call. Device loss is recorded the same way.
        let failure = Arc::new(Mutex::new(None::<String>));
        let record = |failure: &Arc<Mutex<Option<String>>>, what: String| {
            if let Ok(mut f) = failure.lock() {
                f.get_or_insert(what);
            }
        };
        {
            let failure = failure.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                let what = match &e {
                    wgpu::Error::OutOfMemory { .. } => "out of GPU memory".to_string(),
                    other => format!("GPU error: {other}"),
                };
                record(&failure, what)
            }));
        }
        {
            let failure = failure.clone();
            device.set_device_lost_callback(move |reason, msg| {
                // `Destroyed` is our own drop of the device, not a failure.
                if reason != wgpu::DeviceLostReason::Destroyed {
                    record(&failure, format!("GPU device lost ({msg})"));
                }
            });
        }

        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("modal_step bindings"),
            entries: &contract::layout_entries(),
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("modal_step layout"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let use_subgroups = device.features().contains(wgpu::Features::SUBGROUP);
        Ok(Self {
            ctx: Arc::new(Context {
                device,
                queue,
                info,
                limits,
                precision,
                failure,
                layout,
                pipeline_layout,
                pipelines: Mutex::new(Vec::new()),
            }),
            max_binding_override: None,
            use_subgroups,
            steps_per_dispatch: None,
        })
    }

    /// Test and diagnostic knob: plan batches as if no buffer binding could exceed `bytes`
    /// (forces the automatic splitting into sub-batches and chunk pieces on small batches).
    pub fn with_max_binding_bytes(mut self, bytes: u64) -> Self {
        self.max_binding_override = Some(bytes.max(16));
        self
    }

    /// Test and diagnostic knob: `false` reduces with workgroup memory only, even where the
    /// adapter has subgroup operations (`true` uses them only where the device has them).
    pub fn with_subgroups(mut self, on: bool) -> Self {
        self.use_subgroups = on
            && self
                .ctx
                .device
                .features()
                .contains(wgpu::Features::SUBGROUP);
        self
    }

    /// Test and diagnostic knob: at most `steps` steps per dispatch (`None`: automatic, which is
    /// unlimited except on llvmpipe, whose loop cap it respects). Longer chunks run as several
    /// dispatches with the same results.
    pub fn with_steps_per_dispatch(mut self, steps: Option<usize>) -> Self {
        self.steps_per_dispatch = steps.map(|s| s.max(1));
        self
    }

    /// Whether this backend's batches reduce with subgroup operations.
    pub fn uses_subgroups(&self) -> bool {
        self.use_subgroups
    }

    /// The adapter's name, backend, type and driver.
    pub fn adapter_description(&self) -> String {
        adapter_line(&self.ctx.info)
    }

    /// The largest buffer binding a batch may use: the adapter's limits, the knob, and the
    /// 2 GiB that keeps the shader's `u32` element indices exact.
    pub fn max_binding_bytes(&self) -> u64 {
        let l = &self.ctx.limits;
        let hw = l
            .max_storage_buffer_binding_size
            .min(l.max_buffer_size)
            .min(plan::INDEX_SAFE_BYTES);
        // Bindings must be multiples of 4 bytes; keep the limit one of 8, and leave room for the
        // 16 bytes the read-back buffer adds to the largest output buffer.
        (self
            .max_binding_override
            .map_or(hw.saturating_sub(16), |o| o.min(hw.saturating_sub(16))))
            & !7
    }
}

impl Backend for GpuBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "gpu".into(),
            precision: self.ctx.precision,
            device: adapter_line(&self.ctx.info),
            threads: 0,
        }
    }

    fn create_batch(&self, spec: &BatchSpec) -> Result<Box<dyn Batch>> {
        spec.validate()?;
        self.ctx.check()?;
        let batch = batch::GpuBatch::new(
            self.ctx.clone(),
            spec,
            self.max_binding_bytes(),
            self.use_subgroups,
            self.steps_per_dispatch,
        )?;
        Ok(Box::new(batch))
    }
}

/// `mmcsim gpu info`: every adapter with its backend, type, driver, the features mmcsim uses
/// (f64, subgroups, timestamp queries) and the limits that size its batches.
/// [`Error::GpuUnavailable`] when there is none.
pub fn gpu_info_text() -> Result<String> {
    let instance = instance();
    let all = adapters(&instance);
    if all.is_empty() {
        return Err(Error::GpuUnavailable(format!(
            "no GPU adapter found; {HOW_TO_GET_AN_ADAPTER}"
        )));
    }
    let mut out = String::new();
    for (i, a) in all.iter().enumerate() {
        let info = a.get_info();
        let f = a.features();
        let l = a.limits();
        let yes = |b: bool| if b { "yes" } else { "no" };
        let _ = writeln!(out, "adapter {i}: {}", info.name);
        let _ = writeln!(out, "  backend:      {:?}", info.backend);
        let _ = writeln!(out, "  device type:  {:?}", info.device_type);
        let _ = writeln!(out, "  driver:       {} {}", info.driver, info.driver_info);
        let _ = writeln!(
            out,
            "  vendor/device: {:#06x}/{:#06x}",
            info.vendor, info.device
        );
        let _ = writeln!(
            out,
            "  f64 shaders (SHADER_F64): {}",
            yes(f.contains(wgpu::Features::SHADER_F64))
        );
        let sg = f.contains(wgpu::Features::SUBGROUP);
        let _ = writeln!(
            out,
            "  subgroups (SUBGROUP):     {}{}",
            yes(sg),
            if sg {
                format!(
                    " (size {}..{})",
                    info.subgroup_min_size, info.subgroup_max_size
                )
            } else {
                String::new()
            }
        );
        let _ = writeln!(
            out,
            "  timestamp queries:        {}",
            yes(f.contains(wgpu::Features::TIMESTAMP_QUERY))
        );
        let _ = writeln!(
            out,
            "  max_buffer_size:                     {}",
            l.max_buffer_size
        );
        let _ = writeln!(
            out,
            "  max_storage_buffer_binding_size:     {}",
            l.max_storage_buffer_binding_size
        );
        let _ = writeln!(
            out,
            "  max_storage_buffers_per_shader_stage: {}",
            l.max_storage_buffers_per_shader_stage
        );
        let _ = writeln!(
            out,
            "  max_compute_invocations_per_workgroup: {}",
            l.max_compute_invocations_per_workgroup
        );
        let _ = writeln!(
            out,
            "  max_compute_workgroup_storage_size:  {}",
            l.max_compute_workgroup_storage_size
        );
        let _ = writeln!(
            out,
            "  max_compute_workgroups_per_dimension: {}",
            l.max_compute_workgroups_per_dimension
        );
    }
    Ok(out)
}

/// One adapter as `--backend auto` sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct AdapterSummary {
    /// Name, backend, type and driver.
    pub(crate) line: String,
    /// A software rasteriser (lavapipe, WARP, SwiftShader): slower than the CPU backend.
    pub(crate) software: bool,
    /// Has `SHADER_F64`.
    pub(crate) f64: bool,
}

/// The adapters there are, best first, and opens a backend on the `index`-th when asked.
pub(crate) struct AdapterList {
    adapters: Vec<wgpu::Adapter>,
}

impl AdapterList {
    /// Every adapter wgpu sees.
    pub(crate) fn discover() -> Self {
        Self {
            adapters: adapters(&instance()),
        }
    }

    /// Their summaries, in order.
    pub(crate) fn summaries(&self) -> Vec<AdapterSummary> {
        self.adapters
            .iter()
            .map(|a| {
                let info = a.get_info();
                AdapterSummary {
                    line: adapter_line(&info),
                    software: info.device_type == wgpu::DeviceType::Cpu,
                    f64: a.features().contains(wgpu::Features::SHADER_F64),
                }
            })
            .collect()
    }

    /// A backend on adapter `index`.
    pub(crate) fn open(&self, index: usize, precision: Precision) -> Result<GpuBackend> {
        GpuBackend::on_adapter(&self.adapters[index], precision)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f64_without_shader_f64_is_a_clear_unavailable_error() {
        let e = check_features("Test GPU", wgpu::Features::SUBGROUP, Precision::F64).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let msg = e.to_string();
        assert!(matches!(e, Error::GpuUnavailable(_)));
        for needle in [
            "Test GPU",
            "SHADER_F64",
            "--precision f32",
            "mesa-vulkan-drivers",
            "--backend cpu",
        ] {
            assert!(msg.contains(needle), "{msg:?} lacks {needle:?}");
        }
    }

    #[test]
    fn f64_with_shader_f64_and_f32_anywhere_pass_the_feature_check() {
        check_features("a", wgpu::Features::SHADER_F64, Precision::F64).unwrap();
        check_features("a", wgpu::Features::empty(), Precision::F32).unwrap();
    }

    #[test]
    fn hardware_ranks_before_software() {
        assert!(
            device_rank(wgpu::DeviceType::DiscreteGpu)
                < device_rank(wgpu::DeviceType::IntegratedGpu)
        );
        assert!(device_rank(wgpu::DeviceType::Other) < device_rank(wgpu::DeviceType::Cpu));
    }
}
