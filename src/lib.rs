//! # mmcsim
//!
//! Batch modal integration for spacecraft jitter analysis and Mirror Motion
//! Compensation (MMC) studies.
//!
//! * [`model`]: modal models (frequencies, damping, mass-normalised shapes at named DOFs).
//! * [`discretize`]: the exact per-mode step (first- and zero-order hold), stable for slow modes.
//! * [`backend`]: the batch integrator interface, with the CPU reference in [`backend::cpu`].
//! * [`jitter`]: sliding-window peak-to-peak jitter and windowed RMS, streaming.
//! * [`sim`]: drivers that run a batch over an input record and stream outputs to sinks.
//! * [`mmc`]: the Mirror Motion Compensation pipeline.
//! * [`io`]: model files, input CSVs, outputs.

pub mod acs;
pub mod backend;
pub mod cli;
pub mod discretize;
pub mod disturbance;
pub mod error;
pub mod io;
pub mod jitter;
pub mod mmc;
pub mod model;
pub mod progress;
pub mod scenario;
pub mod sim;
pub mod study;
pub mod validate;

pub use error::{Error, Result};

/// Arcseconds per radian.
pub const ARCSEC_PER_RAD: f64 = 180.0 * 3600.0 / std::f64::consts::PI;
