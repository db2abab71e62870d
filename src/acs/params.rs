//! The `[acs]` table of a scenario file: what the attitude control system must achieve.

use crate::error::{Error, Result};

/// Parameters of the attitude control system (ACS), one PIID law per axis (roll, pitch, yaw).
///
/// Every field has a default, so an empty `[acs]` table gives the EOS A-1 design of the study:
/// a 0.03 Hz closed-loop bandwidth, about one tenth of the 0.208 Hz fundamental solar array mode.
///
/// ```toml
/// [acs]
/// enabled = true          # false: no ACS (no gyro or wheel DOFs needed)
/// bandwidth_hz = 0.03
/// rate_hz = 10.0
/// inertia = [1.5e4, 4.0e4, 4.5e4]   # optional: taken from the model's rigid modes when absent
/// [acs.filter]
/// corner_hz = [0.09, 0.12]
/// zeta = [0.5, 0.5]
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcsParams {
    /// Whether the scenario has an ACS (default true). `false` for a model without rigid-body
    /// attitude-control DOFs (a cantilevered test article, a flexible-only model): no gyros or
    /// wheels are bound and the other keys are ignored.
    pub enabled: bool,
    /// Closed-loop bandwidth, Hz: the -3 dB frequency of `theta / theta_cmd` of each axis.
    pub bandwidth_hz: f64,
    /// Control sample rate, Hz (the wheel torque is held constant between samples).
    pub rate_hz: f64,
    /// Rigid-body inertia about roll, pitch and yaw, kg m^2. `None`: take it from the model
    /// (see [`crate::acs::AcsPlant::from_model`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 3]>,
    /// Loop crossover over the PD zero (the lead zero sits at `crossover / lead_ratio`), `> 1`.
    pub lead_ratio: f64,
    /// Loop crossover over the double zero of the integral terms
    /// (`crossover / integral_ratio`), `> 1`. Larger: more phase margin, slower integral action.
    pub integral_ratio: f64,
    /// Frequency of the fundamental solar array mode, Hz: the structural filter must roll off
    /// before it, and the reports give the loop gain there.
    pub array_mode_hz: f64,
    /// Smallest phase margin of the sampled rigid-body loop a design may have, degrees.
    pub min_phase_margin_deg: f64,
    /// Smallest gain margin of the sampled rigid-body loop, dB, both ways (gain up and,
    /// the loop being conditionally stable, gain down).
    pub min_gain_margin_db: f64,
    /// The 4th-order structural filter on the gyro signal.
    pub filter: StructuralFilter,
}

impl Default for AcsParams {
    fn default() -> Self {
        AcsParams {
            enabled: true,
            bandwidth_hz: 0.03,
            rate_hz: 10.0,
            inertia: None,
            lead_ratio: 4.0,
            integral_ratio: 8.0,
            array_mode_hz: 0.208,
            min_phase_margin_deg: 25.0,
            min_gain_margin_db: 4.0,
            filter: StructuralFilter::default(),
        }
    }
}

/// A 4th-order low-pass structural filter: two 2nd-order sections in series,
/// `prod_i w_i^2 / (s^2 + 2 zeta_i w_i s + w_i^2)` with `w_i = 2 pi corner_hz[i]` (unit DC gain).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StructuralFilter {
    /// Corner (natural) frequency of each section, Hz; both below the array mode.
    pub corner_hz: [f64; 2],
    /// Damping ratio of each section, in `(0, 2]`.
    pub zeta: [f64; 2],
}

impl Default for StructuralFilter {
    fn default() -> Self {
        // 0.09 and 0.12 Hz at zeta 0.5: the loop gain at 0.208 Hz is about -46 dB while the
        // filter costs about 25 degrees of phase at the 0.015 Hz crossover (docs/acs.md).
        StructuralFilter {
            corner_hz: [0.09, 0.12],
            zeta: [0.5, 0.5],
        }
    }
}

impl AcsParams {
    /// Checks every field; errors name `place: acs.field`.
    pub fn validate(&self, place: &str) -> Result<()> {
        let bad = |field: &str, what: String| Error::input(format!("{place}: acs.{field}"), what);
        let positive = |field: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(
                    field,
                    format!("must be a positive finite number, got {v}"),
                ))
            }
        };
        positive("bandwidth_hz", self.bandwidth_hz)?;
        positive("rate_hz", self.rate_hz)?;
        positive("array_mode_hz", self.array_mode_hz)?;
        if let Some(inertia) = self.inertia {
            for (axis, &i) in AXES.iter().zip(&inertia) {
                if !(i.is_finite() && i > 0.0) {
                    return Err(bad(
                        "inertia",
                        format!(
                            "{axis} inertia must be a positive finite number of kg m^2, got {i}"
                        ),
                    ));
                }
            }
        }
        for (field, v) in [
            ("lead_ratio", self.lead_ratio),
            ("integral_ratio", self.integral_ratio),
        ] {
            if !(v.is_finite() && v > 1.0) {
                return Err(bad(field, format!("must be a finite number above 1 (the zero must lie below the crossover), got {v}")));
            }
        }
        if !(self.min_phase_margin_deg.is_finite()
            && (0.0..90.0).contains(&self.min_phase_margin_deg))
        {
            return Err(bad(
                "min_phase_margin_deg",
                format!(
                    "must be in [0, 90) degrees, got {}",
                    self.min_phase_margin_deg
                ),
            ));
        }
        if !(self.min_gain_margin_db.is_finite() && self.min_gain_margin_db >= 0.0) {
            return Err(bad(
                "min_gain_margin_db",
                format!(
                    "must be a finite number of dB >= 0, got {}",
                    self.min_gain_margin_db
                ),
            ));
        }
        for (k, (&f, &z)) in self
            .filter
            .corner_hz
            .iter()
            .zip(&self.filter.zeta)
            .enumerate()
        {
            if !(f.is_finite() && f > 0.0) {
                return Err(bad(
                    "filter.corner_hz",
                    format!(
                        "section {} corner must be a positive number of Hz, got {f}",
                        k + 1
                    ),
                ));
            }
            if f >= self.array_mode_hz {
                return Err(bad(
                    "filter.corner_hz",
                    format!(
                        "section {} corner {f} Hz is not below the solar array mode ({} Hz): the structural filter must roll off before it",
                        k + 1,
                        self.array_mode_hz
                    ),
                ));
            }
            if f <= self.bandwidth_hz {
                return Err(bad(
                    "filter.corner_hz",
                    format!(
                        "section {} corner {f} Hz is not above the closed-loop bandwidth ({} Hz)",
                        k + 1,
                        self.bandwidth_hz
                    ),
                ));
            }
            if !(z.is_finite() && z > 0.0 && z <= 2.0) {
                return Err(bad(
                    "filter.zeta",
                    format!("section {} damping must be in (0, 2], got {z}", k + 1),
                ));
            }
        }
        // The sampled loop is analysed up to the Nyquist frequency; the filter must sit well below it.
        let nyquist = 0.5 * self.rate_hz;
        let f_max = self.filter.corner_hz.iter().cloned().fold(0.0, f64::max);
        if nyquist <= 4.0 * f_max.max(self.array_mode_hz) {
            return Err(bad(
                "rate_hz",
                format!(
                    "{} Hz is too slow: the Nyquist frequency must exceed 4 x max(filter corner, array mode) = {} Hz",
                    self.rate_hz,
                    4.0 * f_max.max(self.array_mode_hz)
                ),
            ));
        }
        Ok(())
    }

    /// Control period `1 / rate_hz`, s.
    pub fn ts(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// How many integrator steps of length `dt` make one control period; an error
    /// (naming `place: acs.rate_hz`) unless the period is a whole multiple of `dt` to 1e-9.
    pub fn steps_per_sample(&self, dt: f64, place: &str) -> Result<usize> {
        let ratio = self.ts() / dt;
        let n = ratio.round();
        if !(dt.is_finite() && dt > 0.0) || n < 1.0 || (ratio - n).abs() > 1e-9 * n {
            return Err(Error::input(
                format!("{place}: acs.rate_hz"),
                format!("the control period {} s is not a whole multiple of the integration step {dt} s", self.ts()),
            ));
        }
        Ok(n as usize)
    }
}

/// Axis names, in the order of every 3-vector of this module.
pub const AXES: [&str; 3] = ["roll", "pitch", "yaw"];
