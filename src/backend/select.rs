//! `--backend cpu|reference|gpu|auto` and `--precision f32|f64`: which backend a run gets, and why.

use crate::backend::gpu::{AdapterList, AdapterSummary, GpuBackend};
use crate::backend::host::cpu_model;
use crate::backend::reference::ReferenceBackend;
use crate::backend::simd::CpuBackend;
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

/// The backend for `--backend kind --precision precision` (`threads` for the CPU backends), and a
/// line saying what was chosen and why.
pub fn select_backend(
    kind: BackendKind,
    precision: Precision,
    threads: Option<usize>,
) -> Result<(Box<dyn Backend>, String)> {
    let fast = |why: String| -> (Box<dyn Backend>, String) {
        let b = CpuBackend::new(precision, threads);
        let why = format!("{why}; {}", b.info().device);
        (Box::new(b), why)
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
        BackendKind::Gpu => {
            let gpu = GpuBackend::new(precision, None)?;
            let why = format!("gpu: adapter {} ({precision})", gpu.adapter_description());
            Ok((Box::new(gpu), why))
        }
        BackendKind::Auto => {
            let list = AdapterList::discover();
            match auto_choice(&list.summaries(), precision)? {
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
