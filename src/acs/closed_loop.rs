//! The sampled 3-axis closed loop: rigid axes plus flexible modes seen by the gyros and driven by
//! the wheels, each discretised exactly with ZOH over the control period; its eigenvalues and
//! the per-axis margins of the sampled loop.

use nalgebra::{Complex, DMatrix, Schur};

use super::design::{mode_response, sampled_grid, z_minus_one, AcsDesign};
use super::freq::{self, LoopReport};
use super::params::AXES;
use crate::discretize::{discretize, Hold};
use crate::error::{Error, Result};
use crate::model::ModalModel;

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// A flexible mode as the ACS sees it: `q'' + 2 zeta omega q' + omega^2 q = sum_a wheel[a] u_a`,
/// and the gyro angle of axis `a` gets `gyro[a] q` on top of the rigid attitude.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlexMode {
    /// Circular frequency, rad/s (`> 0`).
    pub omega: f64,
    /// Modal damping ratio.
    pub zeta: f64,
    /// Mode shape at the NAVBASE gyro of each axis (rad per unit modal coordinate).
    pub gyro: [f64; 3],
    /// Mode shape at the reaction wheel torque of each axis (modal force per N m).
    pub wheel: [f64; 3],
}

/// What the ACS sees of a modal model: per-axis rigid inertia and the flexible modes.
#[derive(Debug, Clone, PartialEq)]
pub struct AcsPlant {
    /// Rigid inertia of each axis, kg m^2: `1 / sum over rigid modes of gyro * wheel`.
    pub inertia: [f64; 3],
    /// The flexible modes (`omega > 0`) up to the frequency asked for.
    pub flex: Vec<FlexMode>,
}

impl AcsPlant {
    /// Extracts the plant from `model`: `gyro` names the three output DOFs (NAVBASE rotations,
    /// rad) and `wheel` the three input DOFs (wheel torques, N m), roll/pitch/yaw. Flexible modes
    /// above `max_hz` are left out. Cross-axis rigid coupling (a gyro seeing another axis's
    /// wheel through the rigid modes) is ignored: each axis is `1/(I s^2)`.
    pub fn from_model(
        model: &ModalModel,
        gyro: [&str; 3],
        wheel: [&str; 3],
        max_hz: f64,
        place: &str,
    ) -> Result<AcsPlant> {
        let mut g_rows = [0usize; 3];
        let mut w_rows = [0usize; 3];
        for a in 0..3 {
            g_rows[a] = model.output_index(gyro[a]).ok_or_else(|| {
                Error::input(
                    format!("{place}: acs.gyro"),
                    format!(
                        "{} gyro `{}` is not an output DOF of model `{}`",
                        AXES[a], gyro[a], model.name
                    ),
                )
            })?;
            w_rows[a] = model.input_index(wheel[a]).ok_or_else(|| {
                Error::input(
                    format!("{place}: acs.wheel"),
                    format!(
                        "{} wheel `{}` is not an input DOF of model `{}`",
                        AXES[a], wheel[a], model.name
                    ),
                )
            })?;
        }
        let mut inertia = [0.0; 3];
        for a in 0..3 {
            let compliance: f64 = model
                .rigid_modes()
                .iter()
                .map(|&i| model.phi_out[(g_rows[a], i)] * model.phi_in[(w_rows[a], i)])
                .sum();
            if !(compliance.is_finite() && compliance > 0.0) {
                return Err(Error::input(
                    format!("{place}: acs.inertia"),
                    format!(
                        "the rigid modes of model `{}` give {} gyro `{}` / wheel `{}` a compliance of {compliance} (must be > 0); give acs.inertia",
                        model.name, AXES[a], gyro[a], wheel[a]
                    ),
                ));
            }
            inertia[a] = 1.0 / compliance;
        }
        let flex = (0..model.n_modes())
            .filter(|&i| model.omega[i] > 0.0 && model.omega[i] <= TWO_PI * max_hz)
            .map(|i| FlexMode {
                omega: model.omega[i],
                zeta: model.zeta[i],
                gyro: g_rows.map(|r| model.phi_out[(r, i)]),
                wheel: w_rows.map(|r| model.phi_in[(r, i)]),
            })
            .collect();
        Ok(AcsPlant { inertia, flex })
    }
}

/// One closed-loop pole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole {
    /// z-plane eigenvalue.
    pub z: Complex<f64>,
    /// Equivalent s-plane frequency `|ln(z)/ts| / 2 pi`, Hz.
    pub freq_hz: f64,
    /// Equivalent damping ratio `-Re(s)/|s|`.
    pub zeta: f64,
}

/// The sampled closed loop with a given set of flexible modes.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    /// Every eigenvalue of the closed loop (plant and controller states), sorted by frequency.
    pub poles: Vec<Pole>,
    /// Whether every eigenvalue is strictly inside the unit circle.
    pub stable: bool,
    /// Largest `|z|`.
    pub max_abs_z: f64,
    /// Per-axis margins of the sampled loop, broken at that axis's wheel with the others open,
    /// including each flexible mode's diagonal term `gyro[a] * wheel[a]`.
    pub margins: [LoopReport; 3],
}

/// The eigenvalues of a sampled closed loop ([`AcsDesign::closed_loop_poles`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopPoles {
    /// Every eigenvalue of the closed loop (plant and controller states), sorted by frequency.
    pub poles: Vec<Pole>,
    /// Whether every eigenvalue is strictly inside the unit circle.
    pub stable: bool,
    /// Largest `|z|`.
    pub max_abs_z: f64,
}

/// Eigenvalues of a real square matrix, after diagonal balancing (the closed loop mixes `1/I`
/// with gains of order `I`, which unbalanced QR handles poorly).
pub(crate) fn eigenvalues(mut m: DMatrix<f64>) -> Result<Vec<Complex<f64>>> {
    balance(&mut m);
    let n = m.nrows();
    let schur = Schur::try_new(m, f64::EPSILON, 1000 * n.max(1)).ok_or_else(|| {
        Error::Numerical(format!(
            "the QR iteration did not converge on the {n} x {n} closed-loop matrix"
        ))
    })?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Osborne balancing by powers of two (exact, eigenvalues unchanged): scale row and column `i`
/// so their off-diagonal 1-norms match, until no scaling changes by more than 5 %.
fn balance(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for _ in 0..100 {
        let mut changed = false;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            let s = c + r;
            while c < r / 2.0 {
                c *= 2.0;
                r /= 2.0;
                f *= 2.0;
            }
            while c >= r * 2.0 {
                c /= 2.0;
                r *= 2.0;
                f /= 2.0;
            }
            if (c + r) < 0.95 * s {
                changed = true;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
        if !changed {
            break;
        }
    }
}

impl AcsDesign {
    /// The sampled closed loop with `flex` added to the rigid axes: every mode is discretised
    /// exactly with ZOH over the control period ([`discretize`]), the wheel torque is held
    /// between samples, and `u = -C(z) theta` closes the loop on all three axes at once.
    pub fn analyse(&self, flex: &[FlexMode]) -> Result<ClosedLoop> {
        let ClosedLoopPoles {
            poles,
            stable,
            max_abs_z,
        } = self.closed_loop_poles(flex)?;
        let (ts, inertia) = (self.discrete.ts, self.inertia());
        let steps: Vec<_> = flex
            .iter()
            .map(|m| discretize(m.omega, m.zeta, ts, Hold::Zero))
            .collect();
        let rigid = discretize(0.0, 0.0, ts, Hold::Zero);
        let dense: Vec<(f64, f64)> = flex.iter().map(|m| (m.omega, m.zeta)).collect();
        let grid = sampled_grid(&self.params, &dense);
        let array_w = TWO_PI * self.params.array_mode_hz;
        let margins = std::array::from_fn(|a| {
            let ax = &self.axes[a];
            let plant = |w: f64| {
                let zm1 = z_minus_one(w, ts);
                let mut p = mode_response(&rigid, zm1) / inertia[a];
                for (m, sc) in flex.iter().zip(&steps) {
                    p += mode_response(sc, zm1) * (m.gyro[a] * m.wheel[a]);
                }
                p
            };
            freq::analyse(&|w| ax.controller_z(w, ts) * plant(w), &grid, array_w)
        });
        Ok(ClosedLoop {
            poles,
            stable,
            max_abs_z,
            margins,
        })
    }

    /// The eigenvalues of the sampled closed loop of [`analyse`](Self::analyse), without its
    /// margins: what a stability check needs. (The margins sum every flexible mode at each
    /// point of a frequency grid dense around each mode: with a truth model's hundreds of
    /// modes they cost several times the eigenvalues, about 15 % of a 10 s study's CPU time.)
    pub fn closed_loop_poles(&self, flex: &[FlexMode]) -> Result<ClosedLoopPoles> {
        let ts = self.discrete.ts;
        let inertia = self.inertia();
        let np = 6 + 2 * flex.len();
        let mut fp = DMatrix::zeros(np, np);
        let mut gp = DMatrix::zeros(np, 3);
        let mut hp = DMatrix::zeros(3, np);
        let put = |fp: &mut DMatrix<f64>, k: usize, omega: f64, zeta: f64| {
            let sc = discretize(omega, zeta, ts, Hold::Zero);
            let f = sc.transition();
            for (r, row) in f.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    fp[(k + r, k + c)] = *v;
                }
            }
            sc.g0
        };
        for a in 0..3 {
            let g0 = put(&mut fp, 2 * a, 0.0, 0.0);
            gp[(2 * a, a)] = g0[0] / inertia[a];
            gp[(2 * a + 1, a)] = g0[1] / inertia[a];
            hp[(a, 2 * a)] = 1.0;
        }
        for (m, mode) in flex.iter().enumerate() {
            let k = 6 + 2 * m;
            let g0 = put(&mut fp, k, mode.omega, mode.zeta);
            for a in 0..3 {
                gp[(k, a)] = g0[0] * mode.wheel[a];
                gp[(k + 1, a)] = g0[1] * mode.wheel[a];
                hp[(a, k)] = mode.gyro[a];
            }
        }
        let d = &self.discrete;
        let nc = d.ad.nrows();
        let mut cl = DMatrix::zeros(np + nc, np + nc);
        // x_p+ = (Fp - Gp Dd Hp) x_p - Gp Cd x_c ;  x_c+ = Bd Hp x_p + Ad x_c.
        cl.view_mut((0, 0), (np, np))
            .copy_from(&(&fp - &gp * &d.dd * &hp));
        cl.view_mut((0, np), (np, nc)).copy_from(&(-(&gp * &d.cd)));
        cl.view_mut((np, 0), (nc, np)).copy_from(&(&d.bd * &hp));
        cl.view_mut((np, np), (nc, nc)).copy_from(&d.ad);
        let mut poles: Vec<Pole> = eigenvalues(cl)?
            .into_iter()
            .map(|z| {
                let s = z.ln() / ts;
                let w = s.norm();
                Pole {
                    z,
                    freq_hz: w / TWO_PI,
                    zeta: if w > 0.0 { -s.re / w } else { 1.0 },
                }
            })
            .collect();
        poles.sort_by(|a, b| {
            a.freq_hz
                .total_cmp(&b.freq_hz)
                .then(a.z.im.total_cmp(&b.z.im))
        });
        let max_abs_z = poles.iter().map(|p| p.z.norm()).fold(0.0, f64::max);
        let stable = poles.iter().all(|p| p.z.norm() < 1.0);
        Ok(ClosedLoopPoles {
            poles,
            stable,
            max_abs_z,
        })
    }

    fn inertia(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.axes[a].inertia)
    }

    /// [`AcsDesign::closed_loop_poles`], refusing (an error naming `place: acs.filter`) a closed loop that
    /// is not stable with these flexible modes: a scenario must not run an unstable ACS.
    pub fn require_stable(&self, flex: &[FlexMode], place: &str) -> Result<ClosedLoopPoles> {
        let cl = self.closed_loop_poles(flex)?;
        if !cl.stable {
            let worst = cl
                .poles
                .iter()
                .max_by(|a, b| a.z.norm().total_cmp(&b.z.norm()))
                .expect("a closed loop has poles");
            return Err(Error::input(
                format!("{place}: acs.filter"),
                format!(
                    "the ACS closed loop with the model's flexible modes is unstable: pole |z| = {:.6} at {:.4} Hz; lower acs.bandwidth_hz or the acs.filter corners",
                    worst.z.norm(),
                    worst.freq_hz
                ),
            ));
        }
        Ok(cl)
    }
}
