//! The DOF rows a study reads and drives, and the named output rows of each batch.

use std::ops::Range;

use crate::backend::Quantity;
use crate::error::{Error, Result};
use crate::model::ModalModel;
use crate::scenario::{Bindings, Compensation};

/// DOF rows the pipeline reads and drives (model row indices, 0-based).
///
/// A binding the scenario does not need (no ACS: no gyro or wheel; no compensation: no gimbal,
/// sensor or mirror) is resolved when the model has it, for the histories, and is otherwise
/// empty (`None` or an empty list); a binding it needs must resolve.
#[derive(Debug, Clone)]
pub struct Rows {
    /// LOS outputs per axis.
    pub los: Vec<usize>,
    /// Base rotation outputs per axis (empty when unused and absent).
    pub base: Vec<usize>,
    /// Gimbal torque inputs per axis (empty when unused and absent).
    pub gimbal_torque: Vec<usize>,
    /// Gimbal angle outputs per axis (empty when unused and absent).
    pub gimbal_angle: Vec<usize>,
    /// Gyro outputs, roll/pitch/yaw (`None` without an ACS).
    pub gyro: Option<[usize; 3]>,
    /// Wheel inputs, roll/pitch/yaw (`None` without an ACS).
    pub wheel: Option<[usize; 3]>,
    /// Feedback sensor outputs per axis (empty unless NAVBASE feedback).
    pub sensor: Vec<usize>,
    /// Axis names (from the LOS DOF names).
    pub axis_names: Vec<String>,
}

/// What the scenario uses, which decides the bindings that must resolve.
#[derive(Debug, Clone, Copy)]
pub struct Needs {
    /// The ACS is on: gyros and wheels.
    pub acs: bool,
    /// The scenario's compensation.
    pub compensation: Compensation,
}

impl Rows {
    /// Resolves the bindings against `model`; `place` names the scenario in errors.
    pub fn resolve(model: &ModalModel, b: &Bindings, needs: Needs, place: &str) -> Result<Rows> {
        let missing = |field: &str, name: &str, kind: &str| {
            Error::input(
                format!("{place}: bindings.{field}"),
                format!("`{name}` is not an {kind} DOF of model `{}`", model.name),
            )
        };
        // Every name, or the first missing one.
        fn all<'n>(
            names: &'n [String],
            find: &dyn Fn(&str) -> Option<usize>,
        ) -> std::result::Result<Vec<usize>, &'n str> {
            names.iter().map(|n| find(n).ok_or(n.as_str())).collect()
        }
        let out = |n: &str| model.output_index(n);
        let inp = |n: &str| model.input_index(n);
        // Required: every name must resolve. Optional: all of them, or none.
        let list = |field: &str, names: &[String], input: bool, required: bool| {
            let kind = if input { "input" } else { "output" };
            let found = if input {
                all(names, &inp)
            } else {
                all(names, &out)
            };
            match found {
                Ok(v) => Ok(v),
                Err(name) if required => Err(missing(field, name, kind)),
                Err(_) => Ok(Vec::new()),
            }
        };
        let three = |field: &str, names: &[String; 3], input: bool| -> Result<Option<[usize; 3]>> {
            if !needs.acs {
                return Ok(None);
            }
            let v = list(field, names, input, true)?;
            Ok(Some([v[0], v[1], v[2]]))
        };
        let compensated = needs.compensation != Compensation::None;
        let los = list("los", &b.los, false, true)?;
        let rows = Rows {
            base: list(
                "base",
                &b.base,
                false,
                needs.compensation == Compensation::Mmc,
            )?,
            gimbal_torque: list("gimbal_torque", &b.gimbal_torque, true, compensated)?,
            gimbal_angle: list("gimbal_angle", &b.gimbal_angle, false, compensated)?,
            gyro: three("gyro", &b.gyro, false)?,
            wheel: three("wheel", &b.wheel, true)?,
            sensor: list(
                "feedback_sensor",
                &b.feedback_sensor,
                false,
                needs.compensation == Compensation::NavbaseFeedback,
            )?,
            axis_names: b.los.clone(),
            los,
        };
        rows.check_axes(b, place)?;
        Ok(rows)
    }

    /// Every per-axis list that is present has one entry per LOS axis.
    fn check_axes(&self, b: &Bindings, place: &str) -> Result<()> {
        let axes = self.los.len();
        if axes == 0 {
            return Err(Error::input(
                format!("{place}: bindings.los"),
                "needs at least one line-of-sight output",
            ));
        }
        for (field, n) in [
            ("base", self.base.len()),
            ("gimbal_torque", self.gimbal_torque.len()),
            ("gimbal_angle", self.gimbal_angle.len()),
            ("feedback_sensor", self.sensor.len()),
        ] {
            if n != 0 && n != axes {
                return Err(Error::input(
                    format!("{place}: bindings.{field}"),
                    format!(
                        "has {n} entries for {axes} line-of-sight axes ({})",
                        b.los.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Number of compensated axes.
    pub fn n_axes(&self) -> usize {
        self.los.len()
    }
}

/// The output rows of a batch, by name: the batch's `phi_out` rows are the DOF rows of every
/// entry in order, and [`range`](Self::range) says where an entry's rows are in each output
/// sample (no offset arithmetic at the call sites).
#[derive(Debug, Clone)]
pub struct OutputMap<K> {
    entries: Vec<(K, Range<usize>)>,
    /// Model output rows, in batch order.
    pub rows: Vec<usize>,
    /// What each batch row reads.
    pub quantities: Vec<Quantity>,
}

impl<K: Copy + PartialEq + std::fmt::Debug> OutputMap<K> {
    /// An empty map.
    pub fn new() -> Self {
        Self {
            entries: Vec::new(),
            rows: Vec::new(),
            quantities: Vec::new(),
        }
    }

    /// Appends `rows` (model output rows) read as `quantity`, under `key`.
    pub fn push(&mut self, key: K, rows: &[usize], quantity: Quantity) -> &mut Self {
        let start = self.rows.len();
        self.rows.extend_from_slice(rows);
        self.quantities
            .extend(std::iter::repeat_n(quantity, rows.len()));
        self.entries.push((key, start..self.rows.len()));
        self
    }

    /// Where the rows of `key` are in an output sample (empty if `key` was not pushed).
    pub fn range(&self, key: K) -> Range<usize> {
        self.entries
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, r)| r.clone())
            .unwrap_or(0..0)
    }

    /// Number of output rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no output rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

impl<K: Copy + PartialEq + std::fmt::Debug> Default for OutputMap<K> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_map_names_consecutive_ranges() {
        #[derive(Debug, Clone, Copy, PartialEq)]
        enum K {
            A,
            B,
            C,
        }
        let mut m = OutputMap::new();
        m.push(K::A, &[7, 8], Quantity::Displacement).push(
            K::B,
            &[3, 4, 5],
            Quantity::Acceleration,
        );
        assert_eq!(m.range(K::A), 0..2);
        assert_eq!(m.range(K::B), 2..5);
        assert_eq!(m.range(K::C), 0..0);
        assert_eq!(m.rows, vec![7, 8, 3, 4, 5]);
        assert_eq!(m.quantities[2], Quantity::Acceleration);
        assert_eq!(m.len(), 5);
    }
}
