//! The attitude control system (ACS) of the EOS A-1 study: per axis a PIID (proportional,
//! integral, double integral, derivative) law behind a 4th-order structural filter, in state
//! space, reading the gyro angle at NAVBASE and commanding reaction-wheel torque, sampled at
//! `rate_hz` with the wheel torque held between samples.
//!
//! * [`AcsParams`]: the `[acs]` table (bandwidth 0.03 Hz, 10 Hz, filter, loop shape).
//! * [`AcsDesign::new`]: gains by bisection on the loop crossover so that the closed-loop `-3 dB`
//!   bandwidth is met; continuous and sampled margins; refusal of a design that cannot be met.
//! * [`AcsDesign::analyse`]: the sampled 3-axis closed loop with flexible modes, its eigenvalues
//!   and margins; [`AcsDesign::closed_loop_poles`], the eigenvalues alone;
//!   [`AcsDesign::require_stable`] refuses an unstable one (from the eigenvalues).
//! * [`DiscreteAcs`], [`AcsBank`]: the controller that runs between integrator chunks, one state
//!   per case. Sign: the torque on the spacecraft is `u = -C(z) theta`.
//! * [`info_text`]: the `mmcsim acs info` report.
//!
//! The method and the default numbers are in `docs/acs.md`.

mod bank;
mod closed_loop;
mod design;
pub mod freq;
mod params;
mod report;

pub use bank::{AcsBank, DiscreteAcs};
pub use closed_loop::{AcsPlant, ClosedLoop, ClosedLoopPoles, FlexMode, Pole};
pub use design::{
    c2d_zoh, controller_state_space, filter_response, gains_for_crossover, AcsDesign, AxisDesign,
    PiidGains,
};
pub use freq::LoopReport;
pub use params::{AcsParams, StructuralFilter, AXES};
pub use report::info_text;

#[cfg(test)]
mod tests;
