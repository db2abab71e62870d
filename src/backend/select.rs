//! `--backend cpu|reference|gpu|auto` and `--precision f32|f64`: which backend a run gets, and why.

use crate::backend::gpu::{AdapterList, AdapterSummary, GpuBackend, HOW_TO_GET_AN_ADAPTER};
use crate::backend::host::cpu_model;
use crate::backend::mixed::{MixedBackend, Split};
use crate::backend::reference::ReferenceBackend;
use crate::backend::CpuBackend;
use crate::backend::{Backend, Precision};
use crate::error::{Error, Result};

/// The backend asked for on the command line.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The fast CPU backend (SIMD, f32 or f64, all cores).
    Cpu,
    /// The plain CPU reference backend that reads like the shader (f64 only): what validates the others.
    Reference,
    /// A GPU adapter through wgpu; an error if there is none.
    Gpu,
    /// A hardware GPU adapter that supports the precision when there is one, otherwise the fast CPU backend.
    Auto,
}

/// The error for `--backend reference --precision f32`.
fn reference_f32_error() -> Error {
    Error::input(
        "--precision",
        "the CPU reference backend computes in f64; use --precision f64, --backend cpu or --backend gpu",
    )
}

/// What `--backend auto` does with the adapters there are: `Some(index)` of the adapter to use,
/// or `None` for the fast CPU backend, with the reason. A software adapter (lavapipe) is never
/// chosen: it runs on the same cores as the CPU backend, and slower.
pub(crate) fn auto_choice(
    adapters: &[AdapterSummary],
    precision: Precision,
) -> Result<(Option<usize>, String)> {
    let fits = |a: &AdapterSummary| precision == Precision::F32 || a.f64;
    if let Some(i) = adapters.iter().position(|a| !a.software && fits(a)) {
        return Ok((Some(i), format!("auto: GPU adapter {}", adapters[i].line)));
    }
    let found = if adapters.is_empty() {
        "no GPU adapter found".to_string()
    } else {
        format!(
            "adapters found: {}",
            adapters
                .iter()
                .map(|a| {
                    let soft = if a.software {
                        " [software, slower than the CPU backend]"
                    } else {
                        ""
                    };
                    format!(
                        "{}{soft}{}",
                        a.line,
                        if a.f64 { "" } else { " without f64" }
                    )
                })
                .collect::<Vec<_>>()
                .join("; ")
        )
    };
    Ok((
        None,
        format!("auto: fast CPU backend ({}, {precision}): no hardware GPU adapter with {precision} ({found})", cpu_model()),
    ))
}

/// Environment variable that, set to `0`, turns the f32 backends' f64 modes off (plain f32
/// throughout): for `mmcsim bench` comparisons and error studies only.
pub const F32_MIXED_ENV: &str = "MMCSIM_F32_MIXED";

/// Whether `--precision f32` runs the long-memory modes in f64 (the default; see [`crate::backend::mixed`]).
fn f32_mixed() -> bool {
    std::env::var(F32_MIXED_ENV).as_deref() != Ok("0")
}

/// An f32 backend `low` with its long-memory modes ([`Split::f32_default`]: the free modes and
/// the lightly damped slow ones) on `high` in f64, unless [`F32_MIXED_ENV`] turns that off.
/// Their f32 state accumulates rounding over a record (docs/gpu.md, "f32 over whole records").
fn long_memory_modes_in_f64(
    low: Box<dyn Backend>,
    high: impl FnOnce() -> Box<dyn Backend>,
) -> Box<dyn Backend> {
    if f32_mixed() {
        Box::new(MixedBackend::new(low, high(), Split::f32_default()))
    } else {
        low
    }
}

/// The f32 GPU backend on adapter `i` of `list`, its long-memory modes in f64 on the same adapter when
/// it has `SHADER_F64` (a handful of modes: cheap even at 1/32 of the f32 rate), else on the
/// fast CPU backend, which advances them while the GPU runs the flexible modes.
fn gpu_f32(list: &AdapterList, i: usize, threads: Option<usize>) -> Result<Box<dyn Backend>> {
    let low: Box<dyn Backend> = Box::new(list.open(i, Precision::F32)?);
    if !f32_mixed() {
        return Ok(low);
    }
    let high: Box<dyn Backend> = if list.summaries()[i].f64 {
        Box::new(list.open(i, Precision::F64)?)
    } else {
        Box::new(CpuBackend::new(Precision::F64, threads))
    };
    // Side by side: the f64 half runs while `low` waits for the device.
    Ok(Box::new(
        MixedBackend::new(low, high, Split::f32_default()).side_by_side(true),
    ))
}

/// The backend for `--backend kind --precision precision` (`threads` for the CPU backends), and a
/// line saying what was chosen and why.
pub fn select_backend(
    kind: BackendKind,
    precision: Precision,
    threads: Option<usize>,
) -> Result<(Box<dyn Backend>, String)> {
    let fast = |why: String| -> (Box<dyn Backend>, String) {
        let b: Box<dyn Backend> = Box::new(CpuBackend::new(precision, threads));
        let b = match precision {
            Precision::F32 => {
                long_memory_modes_in_f64(b, || Box::new(CpuBackend::new(Precision::F64, threads)))
            }
            Precision::F64 => b,
        };
        let why = format!("{why}; {}", b.info().device);
        (b, why)
    };
    match kind {
        BackendKind::Cpu => Ok(fast(format!("cpu: fast CPU backend ({precision})"))),
        BackendKind::Reference => {
            if precision == Precision::F32 {
                return Err(reference_f32_error());
            }
            let backend = match threads {
                Some(t) => ReferenceBackend::with_threads(t),
                None => ReferenceBackend::new(),
            };
            Ok((
                Box::new(backend),
                format!("reference: CPU reference backend ({})", cpu_model()),
            ))
        }
        BackendKind::Gpu if precision == Precision::F32 => {
            // The adapter GpuBackend::new would pick for f32: the best one (or its error).
            let list = AdapterList::discover();
            if list.summaries().is_empty() {
                return Err(Error::GpuUnavailable(format!(
                    "no GPU adapter found; {HOW_TO_GET_AN_ADAPTER}"
                )));
            }
            let gpu = gpu_f32(&list, 0, threads)?;
            let why = format!("gpu: adapter {} ({precision})", gpu.info().device);
            Ok((gpu, why))
        }
        BackendKind::Gpu => {
            let gpu = GpuBackend::new(precision, None)?;
            let why = format!("gpu: adapter {} ({precision})", gpu.adapter_description());
            Ok((Box::new(gpu), why))
        }
        BackendKind::Auto => {
            let list = AdapterList::discover();
            match auto_choice(&list.summaries(), precision)? {
                (Some(i), why) if precision == Precision::F32 => {
                    Ok((gpu_f32(&list, i, threads)?, why))
                }
                (Some(i), why) => Ok((Box::new(list.open(i, precision)?), why)),
                (None, why) => Ok(fast(why)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn adapter(line: &str, software: bool, f64: bool) -> AdapterSummary {
        AdapterSummary {
            line: line.into(),
            software,
            f64,
        }
    }

    #[test]
    fn reference_with_f32_is_an_input_error_naming_the_option() {
        let e = select_backend(BackendKind::Reference, Precision::F32, None)
            .err()
            .expect("must fail");
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().starts_with("--precision: "), "{e}");
    }

    #[test]
    fn cpu_is_the_fast_backend_in_both_precisions_and_reference_the_plain_one() {
        for p in [Precision::F32, Precision::F64] {
            let (b, why) = select_backend(BackendKind::Cpu, p, Some(1)).unwrap();
            assert_eq!(b.info().backend, "cpu-simd");
            assert_eq!(b.info().precision, p);
            assert_eq!(b.info().threads, 1);
            assert!(why.starts_with("cpu:"));
        }
        let (b, why) = select_backend(BackendKind::Reference, Precision::F64, Some(1)).unwrap();
        assert_eq!(b.info().backend, "cpu");
        assert!(why.starts_with("reference:"));
    }

    #[test]
    fn f32_on_the_cpu_runs_the_long_memory_modes_in_f64() {
        let (b, _) = select_backend(BackendKind::Cpu, Precision::F32, Some(1)).unwrap();
        let device = b.info().device;
        assert!(device.contains("free (omega = 0) modes in f64"), "{device}");
        let (b, _) = select_backend(BackendKind::Cpu, Precision::F64, Some(1)).unwrap();
        assert!(!b.info().device.contains("modes in"), "{}", b.info().device);
    }

    #[test]
    fn auto_prefers_hardware_that_has_the_precision() {
        let list = [
            adapter("llvmpipe", true, true),
            adapter("iGPU", false, false),
            adapter("dGPU", false, true),
        ];
        assert_eq!(auto_choice(&list, Precision::F64).unwrap().0, Some(2));
        assert_eq!(auto_choice(&list, Precision::F32).unwrap().0, Some(1));
    }

    #[test]
    fn auto_never_picks_a_software_adapter() {
        let soft = [
            adapter("llvmpipe", true, true),
            adapter("iGPU", false, false),
        ];
        let (choice, why) = auto_choice(&soft, Precision::F64).unwrap();
        assert_eq!(choice, None);
        assert!(why.contains("iGPU without f64"), "{why}");
        assert_eq!(auto_choice(&soft[..1], Precision::F32).unwrap().0, None);
        assert_eq!(auto_choice(&[], Precision::F64).unwrap().0, None);
        assert_eq!(auto_choice(&[], Precision::F32).unwrap().0, None);
    }
}
