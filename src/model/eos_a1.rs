//! The EOS A-1 class reference model: a documented, deterministic generator of a
//! 655-mode, mass-normalised modal model with the structure the GE Astro Space
//! MMC report published for its (non-public) EOS 5 finite-element model.
//!
//! The derivation of every number is in `docs/eos-a1-model.md`; in short:
//!
//! * **Modes 1-6, rigid body**: translations x, y, z (`1/sqrt(M)` at the CG
//!   translation outputs), rotations roll (x), pitch (y), yaw (z) about the CG
//!   (`1/sqrt(I_axis)` at every rotation DOF about that axis). The inertias follow
//!   from a three-body mass model ([`mass_properties`]): a solid-cylinder bus, a
//!   flat solar-array wing on `-y` and an antenna on a mast beyond the `+x` end; the
//!   wing sits at the CG station, which makes every product of inertia vanish, so
//!   the principal axes are the body axes exactly.
//! * **Modes 7-17, gimbal modes** (`omega = 0`): 7 = CERES roll gimbal, 8 = CERES
//!   yaw gimbal, 9-17 = scan elements of other instruments (their own relative-angle
//!   outputs `gimbal_09_angle` ... `gimbal_17_angle`, zero elsewhere).
//! * **Modes 18-21**: the antenna mast's bending modes (pitch, yaw), below the array
//!   fundamental. They are counted in the *primary-structure* group (everything
//!   that is not the solar array), so that the solar-array group is exactly modes
//!   22-130 with mode 22 its fundamental: 109 array modes, 4 + 525 = 529
//!   primary-structure modes.
//! * **Modes 22-130, solar array** (0.208 Hz to at most 3 Hz). Below 3 Hz the bus is
//!   quasi-rigid (its first mode is above 3 Hz), so every bus DOF about one axis has
//!   the same coefficient, the *hub coefficient* of the mode.
//! * **Modes 131-655, primary structure** (above 3 Hz to at most 150 Hz): local
//!   coefficients at each DOF.
//! * Pinned frequencies: 22 = 0.208 Hz, 42 = 1.009 Hz, 150 = 31.629 Hz,
//!   153 = 33.613 Hz, 155 = 36.123 Hz; the others are interpolated so that the
//!   mode count grows like `f^2` (a 2-D structure), with a small deterministic jitter.
//! * Key modes (18-21, 22, 23, 42, 150, 153, 155) have explicit, named coefficients
//!   in [`EosA1Params`]; the other ("background") modes draw theirs from an inline
//!   splitmix64 generator with envelopes that fall with frequency.
//!
//! ## The CERES gimbal
//!
//! Each CERES gimbal axis has a relative angle `r` with `J_m r'' = tau` (motor torque
//! `tau`); the reaction `-tau` acts on the CERES mount. In modal form the gimbal mode is
//! an `omega = 0` mode with shape `1/sqrt(J_m)` at the relative angle and 0 at every
//! structural DOF, so the gimbal *torque* input row holds `1/sqrt(J_m)` in the gimbal
//! mode and `-phi_ceres_base` in every spacecraft mode (rigid and flexible), and
//! `ceres_los = ceres_base + ceres_gimbal`. The equations stay diagonal. `J_m` is stored
//! in the metadata (`ceres_mirror_inertia_roll`, `ceres_mirror_inertia_yaw`) so a study
//! that varies it can rescale the two gimbal-mode entries.
//!
//! ## Physical-consistency bounds ([`check_bounds`])
//!
//! * **Hub (effective-inertia) bound.** For a quasi-rigid bus carrying cantilevered
//!   appendages with effective inertias `I_e,j`, the free-free modes satisfy
//!   `sum_i beta_i^2 = 1/(I_axis - sum_j I_e,j)` (rigid mode included). Since the
//!   effective inertias sum to no more than the appendages' inertia, every bus DOF
//!   must have `sum over modes 1-130 of phi^2 <= 1/I_hub` with `I_hub` the bus's own
//!   inertia about the CG. Equivalently the implied effective inertia
//!   `I_axis - 1/sum phi^2` is at most the appendage inertia.
//! * **Local sum rule.** For a lumped-mass model `Phi Phi^T = M^-1`, so every DOF
//!   must have `sum over all spacecraft modes of phi^2 <= 1/J_local`, with `J_local`
//!   the lumped inertia of the equipment at that point ([`LOCAL_INERTIA`]).
//!
//! [`generate`] refuses parameters that break either bound.
//!
//! ## Calibration
//!
//! The amplitudes a calibration against the report's three *uncompensated* rows may
//! adjust are named fields: the coefficients of modes 22, 42, 150, 153 and 155 at
//! MODIS-T, AMSU, MLS and CERES (`mode22.modis_t_roll`, `mode22.ceres_base_roll`,
//! `mode150.amsu_roll`, ...). The physical priors that govern the *compensated*
//! results are separate, documented fields and must not be tuned toward the report:
//! `ceres_mirror_inertia_roll/yaw`, `ceres_hf_participation_roll/yaw`, `damping`.

use std::collections::BTreeMap;

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::model::{Dof, ModalModel};

/// Number of modes of the model.
pub const N_MODES: usize = 655;
/// 1-based number of the CERES roll gimbal mode.
pub const MODE_CERES_GIMBAL_ROLL: usize = 7;
/// 1-based number of the CERES yaw gimbal mode.
pub const MODE_CERES_GIMBAL_YAW: usize = 8;
/// 1-based numbers of the antenna appendage modes (primary-structure group).
pub const APPENDAGE_MODES: [usize; 4] = [18, 19, 20, 21];
/// 1-based first and last solar-array mode (109 modes).
pub const SOLAR_ARRAY_MODES: (usize, usize) = (22, 130);
/// 1-based first and last mode of the primary structure above the array (525 modes;
/// with [`APPENDAGE_MODES`] the group has 529).
pub const PRIMARY_MODES: (usize, usize) = (131, 655);
/// The modes the report's significance survey found for AMSU -> CERES roll.
pub const KEY_MODES: [usize; 5] = [22, 42, 150, 153, 155];

/// Input DOFs, in row order of `phi_in`: name and description (all torques, N*m).
pub const INPUTS: [(&str, &str); 8] = [
    (
        "modis_t_roll_torque",
        "roll torque of the MODIS-T diffuser mechanism on its mount",
    ),
    (
        "amsu_roll_torque",
        "roll torque of the AMSU scan mirrors on their mount",
    ),
    (
        "mls_roll_torque",
        "roll torque of the MLS scan mirror on its mount",
    ),
    (
        "rw_torque_roll",
        "reaction-wheel assembly torque about roll (x)",
    ),
    (
        "rw_torque_pitch",
        "reaction-wheel assembly torque about pitch (y)",
    ),
    (
        "rw_torque_yaw",
        "reaction-wheel assembly torque about yaw (z)",
    ),
    (
        "ceres_gimbal_roll_torque",
        "CERES roll gimbal motor torque: drives the mirror, reaction on the mount",
    ),
    (
        "ceres_gimbal_yaw_torque",
        "CERES yaw gimbal motor torque: drives the mirror, reaction on the mount",
    ),
];

/// Output DOFs, in row order of `phi_out`: name, unit and description.
pub const OUTPUTS: [(&str, &str, &str); 21] = [
    (
        "ceres_base_roll",
        "rad",
        "CERES mount rotation about roll (spacecraft modes only)",
    ),
    (
        "ceres_base_yaw",
        "rad",
        "CERES mount rotation about yaw (spacecraft modes only)",
    ),
    (
        "ceres_gimbal_roll",
        "rad",
        "CERES roll gimbal angle relative to the mount (gimbal mode 7 only)",
    ),
    (
        "ceres_gimbal_yaw",
        "rad",
        "CERES yaw gimbal angle relative to the mount (gimbal mode 8 only)",
    ),
    (
        "ceres_los_roll",
        "rad",
        "CERES line of sight about roll: base + gimbal",
    ),
    (
        "ceres_los_yaw",
        "rad",
        "CERES line of sight about yaw: base + gimbal",
    ),
    (
        "navbase_roll",
        "rad",
        "NAVBASE gyro angle about roll (read by the ACS)",
    ),
    (
        "navbase_pitch",
        "rad",
        "NAVBASE gyro angle about pitch (read by the ACS)",
    ),
    (
        "navbase_yaw",
        "rad",
        "NAVBASE gyro angle about yaw (read by the ACS)",
    ),
    ("cg_x", "m", "translation of the spacecraft CG along x"),
    ("cg_y", "m", "translation of the spacecraft CG along y"),
    ("cg_z", "m", "translation of the spacecraft CG along z"),
    (
        "gimbal_09_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 9 only)",
    ),
    (
        "gimbal_10_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 10 only)",
    ),
    (
        "gimbal_11_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 11 only)",
    ),
    (
        "gimbal_12_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 12 only)",
    ),
    (
        "gimbal_13_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 13 only)",
    ),
    (
        "gimbal_14_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 14 only)",
    ),
    (
        "gimbal_15_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 15 only)",
    ),
    (
        "gimbal_16_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 16 only)",
    ),
    (
        "gimbal_17_angle",
        "rad",
        "scan element of another instrument, relative angle (mode 17 only)",
    ),
];

// Physical locations of the structural coefficients of one spacecraft mode ("slots").
const S_MODIS: usize = 0;
const S_AMSU: usize = 1;
const S_MLS: usize = 2;
const S_RW: usize = 3; // 3 axes: 3, 4, 5
const S_CERES_ROLL: usize = 6;
const S_CERES_YAW: usize = 7;
const S_NAV: usize = 8; // 3 axes: 8, 9, 10
const S_CG: usize = 11; // 3 axes: 11, 12, 13
const N_SLOTS: usize = 14;
/// Number of rotation slots (the first 11).
const N_ROT_SLOTS: usize = 11;

/// Axis of each slot: 0 roll, 1 pitch, 2 yaw (rotations); 3, 4, 5 translations x, y, z.
const SLOT_AXIS: [usize; N_SLOTS] = [0, 0, 0, 0, 1, 2, 0, 2, 0, 1, 2, 3, 4, 5];

/// Names of the rotation slots, for error messages and the bound report.
const SLOT_NAME: [&str; N_ROT_SLOTS] = [
    "modis_t roll",
    "amsu roll",
    "mls roll",
    "rw roll",
    "rw pitch",
    "rw yaw",
    "ceres roll",
    "ceres yaw",
    "navbase roll",
    "navbase pitch",
    "navbase yaw",
];

/// Lumped rotational inertia (kg m^2) of the equipment at each rotation DOF location,
/// about the DOF's axis, in slot order (MODIS-T, AMSU, MLS, wheels x/y/z, CERES roll/yaw,
/// NAVBASE x/y/z). Engineering estimates from the instruments' masses and sizes
/// (MODIS-T ~250 kg, AMSU-A1 ~90 kg, MLS ~450 kg, CERES ~45 kg with its mirror locked,
/// wheel assembly ~80 kg, NAVBASE plate ~100 kg). They only enter the local sum rule of
/// [`check_bounds`]: a lumped-mass model has `sum_i phi_k,i^2 = 1/J_k` over all its
/// modes, so a truncated one must stay at or below it.
pub const LOCAL_INERTIA: [f64; N_ROT_SLOTS] = [
    60.0, 15.0, 80.0, 20.0, 20.0, 20.0, 6.0, 6.0, 30.0, 30.0, 30.0,
];

/// Explicit coefficients of a key flexible mode at every named structural DOF
/// (mass-normalised: rad per sqrt(kg m^2) at rotations; the torque-input row of a
/// location equals its rotation coefficient).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyMode {
    /// Frequency, Hz (pinned at the mode's index).
    pub frequency_hz: f64,
    /// Roll coefficient at the MODIS-T mount (also its torque-input row).
    pub modis_t_roll: f64,
    /// Roll coefficient at the AMSU mount.
    pub amsu_roll: f64,
    /// Roll coefficient at the MLS mount.
    pub mls_roll: f64,
    /// Roll coefficient at the reaction-wheel assembly.
    pub rw_roll: f64,
    /// Pitch coefficient at the reaction-wheel assembly.
    pub rw_pitch: f64,
    /// Yaw coefficient at the reaction-wheel assembly.
    pub rw_yaw: f64,
    /// Roll coefficient at the CERES mount (`ceres_base_roll`; the gimbal torque row gets minus it).
    pub ceres_base_roll: f64,
    /// Yaw coefficient at the CERES mount.
    pub ceres_base_yaw: f64,
    /// Roll coefficient at the NAVBASE gyros.
    pub navbase_roll: f64,
    /// Pitch coefficient at the NAVBASE gyros.
    pub navbase_pitch: f64,
    /// Yaw coefficient at the NAVBASE gyros.
    pub navbase_yaw: f64,
}

/// A key high-frequency mode (150, 153, 155): like [`KeyMode`] but without the CERES
/// coefficients, which are the shared physical parameters
/// [`EosA1Params::ceres_hf_participation_roll`] and `..._yaw`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HfKeyMode {
    /// Frequency, Hz (pinned at the mode's index).
    pub frequency_hz: f64,
    /// Roll coefficient at the MODIS-T mount.
    pub modis_t_roll: f64,
    /// Roll coefficient at the AMSU mount (calibration knob for AMSU -> CERES).
    pub amsu_roll: f64,
    /// Roll coefficient at the MLS mount (calibration knob for MLS -> CERES).
    pub mls_roll: f64,
    /// Roll coefficient at the reaction-wheel assembly.
    pub rw_roll: f64,
    /// Pitch coefficient at the reaction-wheel assembly.
    pub rw_pitch: f64,
    /// Yaw coefficient at the reaction-wheel assembly.
    pub rw_yaw: f64,
    /// Roll coefficient at the NAVBASE gyros.
    pub navbase_roll: f64,
    /// Pitch coefficient at the NAVBASE gyros.
    pub navbase_pitch: f64,
    /// Yaw coefficient at the NAVBASE gyros.
    pub navbase_yaw: f64,
}

/// Hub coefficients of a low-frequency mode in which the bus moves as a rigid body:
/// the same value at every bus DOF about each axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HubShape {
    /// Coefficient at every roll DOF of the bus.
    pub roll: f64,
    /// Coefficient at every pitch DOF of the bus.
    pub pitch: f64,
    /// Coefficient at every yaw DOF of the bus.
    pub yaw: f64,
}

/// An appendage mode (18-21): its frequency and hub coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AppendageMode {
    /// Frequency, Hz (below the array fundamental).
    pub frequency_hz: f64,
    /// Coefficient at every roll DOF of the bus.
    pub roll: f64,
    /// Coefficient at every pitch DOF of the bus.
    pub pitch: f64,
    /// Coefficient at every yaw DOF of the bus.
    pub yaw: f64,
}

/// Every parameter of the reference model, with documented defaults
/// (`docs/eos-a1-model.md` derives them). Units SI; coefficients mass-normalised.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EosA1Params {
    /// Total mass, kg (report: 33,000 lb = 14,969 kg; 15,000).
    pub mass_kg: f64,
    /// Bus length along x, m (report: 38 ft; 11.6).
    pub bus_length_m: f64,
    /// Bus diameter, m (report: 10 ft; 3.0). The bus is a uniform solid cylinder.
    pub bus_diameter_m: f64,
    /// Solar-array wing mass, kg (600).
    pub array_mass_kg: f64,
    /// Array span along -y, m (9.0).
    pub array_span_m: f64,
    /// Array chord along x, m (5.0).
    pub array_chord_m: f64,
    /// Distance from the bus axis to the array's inner edge along -y, m (3.0).
    pub array_root_m: f64,
    /// Antenna appendage (mast tip + antenna) mass, kg, a point mass on the bus axis (200).
    pub appendage_mass_kg: f64,
    /// Station of the appendage along +x from the bus centre, m (8.0: a 2.2 m mast
    /// beyond the bus end).
    pub appendage_offset_m: f64,
    /// Modal damping ratio of every mode (report: 0.15 % critical).
    pub damping: f64,
    /// CERES roll gimbal inertia `J_m`, kg m^2 (1.2: the elevation scan head).
    pub ceres_mirror_inertia_roll: f64,
    /// CERES yaw gimbal inertia `J_m`, kg m^2 (2.4: the azimuth assembly).
    pub ceres_mirror_inertia_yaw: f64,
    /// Inertia of each of the nine other scan elements (modes 9-17), kg m^2 (0.5).
    pub other_gimbal_inertia: f64,
    /// CERES mount roll coefficient in modes 150, 153 and 155 (0.02 per sqrt(kg m^2)).
    /// Physical prior, not a calibration knob: the gimbal reaction excites these
    /// modes with resonant gain about `J_m * phi^2 / (2 zeta)` (0.16 at the defaults).
    pub ceres_hf_participation_roll: f64,
    /// CERES mount yaw coefficient in modes 150, 153 and 155 (0.008).
    pub ceres_hf_participation_yaw: f64,
    /// Modes 18-21: bending of the antenna mast, pitch- and yaw-coupled (`roll` 0 by
    /// default: a mass on the roll axis has almost no roll inertia to exchange with the bus).
    pub appendage_modes: [AppendageMode; 4],
    /// Mode 22: the fundamental solar-array mode (out-of-plane bending, roll). Its default
    /// roll coefficients are derived from the *default* wing ([`MODE22_ROLL_FRACTION`] of
    /// its roll inertia, [`single_mode_hub_coefficient`]); they are stored values, so a
    /// caller who changes the wing or bus parameters must set them again (the same two
    /// functions give them), or [`check_bounds`] may refuse the model.
    pub mode22: KeyMode,
    /// Mode 23: the array's first in-plane bending mode (yaw); frequency from the grid.
    pub mode23: HubShape,
    /// Mode 42: a higher solar-array mode at 1.009 Hz.
    pub mode42: KeyMode,
    /// Mode 150: instrument-platform torsion mode, 31.629 Hz.
    pub mode150: HfKeyMode,
    /// Mode 153: instrument-platform torsion mode, 33.613 Hz.
    pub mode153: HfKeyMode,
    /// Mode 155: instrument-platform torsion mode, 36.123 Hz.
    pub mode155: HfKeyMode,
    /// Frequency of mode 130, the last solar-array mode, Hz (2.95; report: up to 3 Hz).
    pub array_max_hz: f64,
    /// Frequency of mode 131, the first primary-structure mode above the array, Hz (3.6).
    pub primary_min_hz: f64,
    /// Frequency of mode 655, Hz (149.5; report: up to 150 Hz).
    pub primary_max_hz: f64,
    /// Seed of the background-mode generator.
    pub background_seed: u64,
    /// Background array modes: largest roll hub coefficient at 0.208 Hz (falls as `sqrt(f22/f)`).
    pub array_background_roll: f64,
    /// Background array modes: largest pitch hub coefficient at 0.208 Hz.
    pub array_background_pitch: f64,
    /// Background array modes: largest yaw hub coefficient at 0.208 Hz.
    pub array_background_yaw: f64,
    /// Background primary modes: largest roll coefficient at 30 Hz (falls as `sqrt(30 Hz/f)`).
    pub primary_background_roll: f64,
    /// Background primary modes: largest pitch/yaw coefficient at 30 Hz.
    pub primary_background_bending: f64,
    /// Below this frequency the primary modes are truss bending modes: their roll
    /// coefficients are scaled by [`EosA1Params::primary_bending_roll_factor`], Hz (30).
    pub primary_torsion_onset_hz: f64,
    /// Roll scale of the primary bending modes below the torsion onset (0.2).
    pub primary_bending_roll_factor: f64,
}

impl Default for EosA1Params {
    fn default() -> Self {
        // Mode 22: the bus rotates rigidly at 0.208 Hz, so every roll DOF has the same hub
        // coefficient, set from the mass model: the mode carries MODE22_ROLL_FRACTION of
        // the wing's roll inertia (the first cantilever mode of a wing whose root is close
        // to the roll axis; see that constant). NAVBASE and wheels sit on the same bus: the
        // same value (collocated, so the ACS sees a minimum-phase mode), modest pitch/yaw.
        let beta22 = 0.0; // set below from the mass model
        let mode22 = KeyMode {
            frequency_hz: 0.208,
            modis_t_roll: beta22,
            amsu_roll: beta22,
            mls_roll: beta22,
            rw_roll: beta22,
            rw_pitch: 5.0e-5,
            rw_yaw: 4.0e-4,
            ceres_base_roll: beta22,
            ceres_base_yaw: 4.0e-4,
            navbase_roll: beta22,
            navbase_pitch: 5.0e-5,
            navbase_yaw: 4.0e-4,
        };
        // Mode 42: second out-of-plane array mode, ~12 % of the wing roll inertia.
        let beta42 = 1.3e-3;
        let mode42 = KeyMode {
            frequency_hz: 1.009,
            modis_t_roll: beta42,
            amsu_roll: beta42,
            mls_roll: beta42,
            rw_roll: beta42,
            rw_pitch: 2.0e-5,
            rw_yaw: 1.0e-4,
            ceres_base_roll: beta42,
            ceres_base_yaw: 1.0e-4,
            navbase_roll: beta42,
            navbase_pitch: 2.0e-5,
            navbase_yaw: 1.0e-4,
        };
        // Modes 150-155: torsion of the instrument platform that carries AMSU and CERES;
        // large at those two, small at the distant MODIS-T, MLS, wheels and NAVBASE.
        let hf = |f: f64, amsu: f64, mls: f64| HfKeyMode {
            frequency_hz: f,
            modis_t_roll: 2.0e-3,
            amsu_roll: amsu,
            mls_roll: mls,
            rw_roll: 5.0e-4,
            rw_pitch: 3.0e-4,
            rw_yaw: 3.0e-4,
            navbase_roll: 5.0e-4,
            navbase_pitch: 3.0e-4,
            navbase_yaw: 3.0e-4,
        };
        let mut p = EosA1Params {
            mass_kg: 15_000.0,
            bus_length_m: 11.6,
            bus_diameter_m: 3.0,
            array_mass_kg: 1300.0,
            array_span_m: 15.0,
            array_chord_m: 5.0,
            array_root_m: 2.0,
            appendage_mass_kg: 200.0,
            appendage_offset_m: 8.0,
            damping: 0.0015,
            ceres_mirror_inertia_roll: 1.2,
            ceres_mirror_inertia_yaw: 2.4,
            other_gimbal_inertia: 0.5,
            ceres_hf_participation_roll: 0.02,
            ceres_hf_participation_yaw: 0.008,
            appendage_modes: [
                // First and second bending of the mast in z (pitch) and y (yaw). Placed
                // between 0.15 and 0.2 Hz, where the ACS structural filter already rolls
                // off: a mast mode inside the 0.09-0.12 Hz filter corners is destabilised
                // by the 0.03 Hz attitude loop at this damping (|z| = 1.00013 at 0.092 Hz).
                AppendageMode {
                    frequency_hz: 0.150,
                    roll: 0.0,
                    pitch: 3.0e-4,
                    yaw: 0.0,
                },
                AppendageMode {
                    frequency_hz: 0.163,
                    roll: 0.0,
                    pitch: 0.0,
                    yaw: 3.0e-4,
                },
                AppendageMode {
                    frequency_hz: 0.181,
                    roll: 0.0,
                    pitch: 1.0e-4,
                    yaw: 0.0,
                },
                AppendageMode {
                    frequency_hz: 0.196,
                    roll: 0.0,
                    pitch: 0.0,
                    yaw: 1.0e-4,
                },
            ],
            mode22,
            mode23: HubShape {
                roll: 3.0e-4,
                pitch: 2.0e-5,
                yaw: 7.0e-4,
            },
            mode42,
            mode150: hf(31.629, 0.015, 0.006),
            mode153: hf(33.613, -0.012, -0.004),
            mode155: hf(36.123, 0.010, 0.005),
            array_max_hz: 2.95,
            primary_min_hz: 3.6,
            primary_max_hz: 149.5,
            background_seed: 0x0E05_A1A1,
            array_background_roll: 2.0e-4,
            array_background_pitch: 2.0e-5,
            array_background_yaw: 8.0e-5,
            primary_background_roll: 2.0e-3,
            primary_background_bending: 3.0e-3,
            primary_torsion_onset_hz: 30.0,
            primary_bending_roll_factor: 0.2,
        };
        let mp = mass_properties(&p);
        let beta22 = single_mode_hub_coefficient(
            mp.inertia[0],
            MODE22_ROLL_FRACTION * mp.appendage_inertia()[0],
        );
        let k = &mut p.mode22;
        for c in [
            &mut k.modis_t_roll,
            &mut k.amsu_roll,
            &mut k.mls_roll,
            &mut k.rw_roll,
            &mut k.ceres_base_roll,
            &mut k.navbase_roll,
        ] {
            *c = beta22;
        }
        p
    }
}

/// Share of the appendages' roll inertia (about the CG) that the default mode 22 carries.
///
/// The first cantilever mode of a uniform wing captures the fraction
/// `(int y phi1)^2 / (int phi1^2 int y^2)` of the wing's rotary inertia about an axis at
/// distance `y_root` from its root: 0.971 for `y_root = 0`, 0.905 at a quarter span
/// (test `first_cantilever_mode_carries_most_of_the_rotary_inertia`). The default wing's
/// root is 1.18 m from the roll axis through the CG, 0.08 of its 15 m span (0.95); 0.94
/// leaves a little for the wing's stiff yoke and for modes 23 and 42.
pub const MODE22_ROLL_FRACTION: f64 = 0.94;

/// The hub coefficient of a single appendage mode of effective inertia `i_e` on a free
/// body of total inertia `i_axis` about that axis: `beta = sqrt(i_e / (i_axis (i_axis - i_e)))`
/// (the single-mode case of the hub identity in the module docs).
pub fn single_mode_hub_coefficient(i_axis: f64, i_e: f64) -> f64 {
    (i_e / (i_axis * (i_axis - i_e))).sqrt()
}

/// Mass properties derived from the three-body mass model (bus, array, appendage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Total mass, kg.
    pub mass: f64,
    /// CG position from the bus centre, m (`z = 0` by construction).
    pub cg: [f64; 2],
    /// Centroid of the array plate, m: `(x, y)`, `x` at the CG station.
    pub array_centroid: [f64; 2],
    /// Principal inertias about the CG, roll (x), pitch (y), yaw (z), kg m^2.
    pub inertia: [f64; 3],
    /// The bus's own inertia about the CG axes ("hub" inertia), kg m^2.
    pub hub_inertia: [f64; 3],
}

impl MassProperties {
    /// Inertia of the appendages (array + antenna) about the CG axes: `inertia - hub_inertia`.
    pub fn appendage_inertia(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| self.inertia[a] - self.hub_inertia[a])
    }
}

/// The mass properties of `p`: a uniform solid-cylinder bus (axis x, centred at the
/// origin), a thin flat array plate in the x-y plane centred at
/// `(x_a, -(array_root + span/2), 0)`, and an appendage point mass at
/// `(appendage_offset, 0, 0)`. Everything lies in `z = 0`, so `I_xz = I_yz = 0`; the
/// array station `x_a = m_app x_app / (M - m_array)` puts the wing at the CG station
/// and makes `I_xy = 0` too (`sum m (x - x_c)(y - y_c) = y_c (x_c (M - m_a) - m_app x_app)`),
/// so the principal axes are the body axes exactly.
pub fn mass_properties(p: &EosA1Params) -> MassProperties {
    let m = p.mass_kg;
    let (m_a, m_app) = (p.array_mass_kg, p.appendage_mass_kg);
    let m_bus = m - m_a - m_app;
    let r = 0.5 * p.bus_diameter_m;
    let (l, b, c) = (p.bus_length_m, p.array_span_m, p.array_chord_m);
    let x_app = p.appendage_offset_m;
    let x_a = m_app * x_app / (m - m_a);
    let y_a = -(p.array_root_m + 0.5 * b);
    let (xc, yc) = ((m_a * x_a + m_app * x_app) / m, m_a * y_a / m);
    // Own inertias about each body's centre: solid cylinder; thin plate (normal z).
    let bus_own = [
        0.5 * m_bus * r * r,
        m_bus * (3.0 * r * r + l * l) / 12.0,
        m_bus * (3.0 * r * r + l * l) / 12.0,
    ];
    let array_own = [
        m_a * b * b / 12.0,
        m_a * c * c / 12.0,
        m_a * (b * b + c * c) / 12.0,
    ];
    // Parallel axis for a body at (x, y, 0): + m (dy^2, dx^2, dx^2 + dy^2).
    let shift = |mass: f64, x: f64, y: f64| {
        let (dx, dy) = (x - xc, y - yc);
        [mass * dy * dy, mass * dx * dx, mass * (dx * dx + dy * dy)]
    };
    let bus_shift = shift(m_bus, 0.0, 0.0);
    let array_shift = shift(m_a, x_a, y_a);
    let app_shift = shift(m_app, x_app, 0.0);
    let hub_inertia = [0, 1, 2].map(|a| bus_own[a] + bus_shift[a]);
    let inertia = [0, 1, 2].map(|a| hub_inertia[a] + array_own[a] + array_shift[a] + app_shift[a]);
    MassProperties {
        mass: m,
        cg: [xc, yc],
        array_centroid: [x_a, y_a],
        inertia,
        hub_inertia,
    }
}

/// The model's random numbers: the crate's one SplitMix64 stream
/// ([`crate::study::sampling::Stream`], Steele, Lea, Flood 2014), seeded with the raw state,
/// so the model is bit-for-bit reproducible on every platform.
#[derive(Debug, Clone)]
struct ModelRng(crate::study::sampling::Stream);

impl ModelRng {
    fn new(seed: u64) -> Self {
        ModelRng(crate::study::sampling::Stream::from_state(seed))
    }

    /// Uniform in `[0, 1)` with 53 random bits (exact conversion).
    fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[-1, 1)`.
    fn symmetric(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }
}

/// Coefficients of one spacecraft mode at the physical slots.
type Shape = [f64; N_SLOTS];

fn hub_shape(roll: f64, pitch: f64, yaw: f64) -> Shape {
    let mut s = [0.0; N_SLOTS];
    for (k, v) in s.iter_mut().enumerate().take(N_ROT_SLOTS) {
        *v = [roll, pitch, yaw][SLOT_AXIS[k]];
    }
    s
}

fn key_shape(k: &KeyMode) -> Shape {
    let mut s = [0.0; N_SLOTS];
    s[S_MODIS] = k.modis_t_roll;
    s[S_AMSU] = k.amsu_roll;
    s[S_MLS] = k.mls_roll;
    s[S_RW] = k.rw_roll;
    s[S_RW + 1] = k.rw_pitch;
    s[S_RW + 2] = k.rw_yaw;
    s[S_CERES_ROLL] = k.ceres_base_roll;
    s[S_CERES_YAW] = k.ceres_base_yaw;
    s[S_NAV] = k.navbase_roll;
    s[S_NAV + 1] = k.navbase_pitch;
    s[S_NAV + 2] = k.navbase_yaw;
    s
}

fn hf_shape(k: &HfKeyMode, ceres_roll: f64, ceres_yaw: f64) -> Shape {
    key_shape(&KeyMode {
        frequency_hz: k.frequency_hz,
        modis_t_roll: k.modis_t_roll,
        amsu_roll: k.amsu_roll,
        mls_roll: k.mls_roll,
        rw_roll: k.rw_roll,
        rw_pitch: k.rw_pitch,
        rw_yaw: k.rw_yaw,
        ceres_base_roll: ceres_roll,
        ceres_base_yaw: ceres_yaw,
        navbase_roll: k.navbase_roll,
        navbase_pitch: k.navbase_pitch,
        navbase_yaw: k.navbase_yaw,
    })
}

/// Fills `f[i0+1..i1]` (0-based, Hz) between the anchors `f[i0]` and `f[i1]` so that
/// `f^2` grows linearly with the index (mode count `~ f^2`), each interior point moved
/// by up to a quarter step in `f^2`: strictly increasing (gaps >= half a step), and
/// only `sqrt` (correctly rounded) is used, so the result is the same on every platform.
fn fill_segment(f: &mut [f64], i0: usize, i1: usize, rng: &mut ModelRng) {
    let (a, b) = (f[i0] * f[i0], f[i1] * f[i1]);
    let step = (b - a) / (i1 - i0) as f64;
    for (k, fi) in f[i0 + 1..i1].iter_mut().enumerate() {
        let jitter = 0.5 * (rng.unit() - 0.5);
        *fi = (a + ((k + 1) as f64 + jitter) * step).sqrt();
    }
}

fn check_params(p: &EosA1Params) -> Result<()> {
    let bad = |field: &str, what: String| Error::input(format!("eos_a1 parameters: {field}"), what);
    let table = toml::Value::try_from(p)
        .map_err(|e| bad("(all)", format!("cannot be represented: {e}")))?;
    // Every number finite.
    fn walk(v: &toml::Value, path: &str, out: &mut Option<String>) {
        match v {
            toml::Value::Float(x) if !x.is_finite() && out.is_none() => {
                *out = Some(path.to_string())
            }
            toml::Value::Table(t) => t
                .iter()
                .for_each(|(k, v)| walk(v, &format!("{path}{k}."), out)),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .for_each(|(i, v)| walk(v, &format!("{path}{i}."), out)),
            _ => {}
        }
    }
    let mut nonfinite = None;
    walk(&table, "", &mut nonfinite);
    if let Some(path) = nonfinite {
        return Err(bad(
            path.trim_end_matches('.'),
            "must be a finite number".into(),
        ));
    }
    for (field, v) in [
        ("mass_kg", p.mass_kg),
        ("bus_length_m", p.bus_length_m),
        ("bus_diameter_m", p.bus_diameter_m),
        ("ceres_mirror_inertia_roll", p.ceres_mirror_inertia_roll),
        ("ceres_mirror_inertia_yaw", p.ceres_mirror_inertia_yaw),
        ("other_gimbal_inertia", p.other_gimbal_inertia),
    ] {
        if v <= 0.0 {
            return Err(bad(field, format!("must be > 0, got {v}")));
        }
    }
    for (field, v) in [
        ("array_mass_kg", p.array_mass_kg),
        ("array_span_m", p.array_span_m),
        ("array_chord_m", p.array_chord_m),
        ("array_root_m", p.array_root_m),
        ("appendage_mass_kg", p.appendage_mass_kg),
        ("appendage_offset_m", p.appendage_offset_m),
        ("damping", p.damping),
        ("primary_bending_roll_factor", p.primary_bending_roll_factor),
    ] {
        if v < 0.0 {
            return Err(bad(field, format!("must be >= 0, got {v}")));
        }
    }
    if p.array_mass_kg + p.appendage_mass_kg >= p.mass_kg {
        return Err(bad(
            "mass_kg",
            format!(
                "{} kg must exceed array + appendage ({} kg): the bus needs mass",
                p.mass_kg,
                p.array_mass_kg + p.appendage_mass_kg
            ),
        ));
    }
    // Frequency anchors in the global mode order.
    let anchors = [
        (
            "appendage_modes[0].frequency_hz",
            p.appendage_modes[0].frequency_hz,
        ),
        (
            "appendage_modes[1].frequency_hz",
            p.appendage_modes[1].frequency_hz,
        ),
        (
            "appendage_modes[2].frequency_hz",
            p.appendage_modes[2].frequency_hz,
        ),
        (
            "appendage_modes[3].frequency_hz",
            p.appendage_modes[3].frequency_hz,
        ),
        ("mode22.frequency_hz", p.mode22.frequency_hz),
        ("mode42.frequency_hz", p.mode42.frequency_hz),
        ("array_max_hz", p.array_max_hz),
        ("primary_min_hz", p.primary_min_hz),
        ("mode150.frequency_hz", p.mode150.frequency_hz),
        ("mode153.frequency_hz", p.mode153.frequency_hz),
        ("mode155.frequency_hz", p.mode155.frequency_hz),
        ("primary_max_hz", p.primary_max_hz),
    ];
    if anchors[0].1 <= 0.0 {
        return Err(bad(
            anchors[0].0,
            format!("must be > 0, got {}", anchors[0].1),
        ));
    }
    for w in anchors.windows(2) {
        if w[1].1 <= w[0].1 {
            return Err(bad(
                w[1].0,
                format!(
                    "({}) must be above {} ({}): modes are numbered by frequency",
                    w[1].1, w[0].0, w[0].1
                ),
            ));
        }
    }
    if p.primary_torsion_onset_hz <= 0.0 {
        return Err(bad(
            "primary_torsion_onset_hz",
            format!("must be > 0, got {}", p.primary_torsion_onset_hz),
        ));
    }
    Ok(())
}

/// The frequencies (Hz) and spacecraft-mode shapes of every mode (gimbal and rigid
/// modes have zero shapes here; they are written separately).
fn frequencies_and_shapes(p: &EosA1Params) -> (Vec<f64>, Vec<Shape>) {
    let mut rng = ModelRng::new(p.background_seed);
    let mut f = vec![0.0; N_MODES];
    let idx = |mode: usize| mode - 1;
    for (k, m) in APPENDAGE_MODES.iter().enumerate() {
        f[idx(*m)] = p.appendage_modes[k].frequency_hz;
    }
    f[idx(22)] = p.mode22.frequency_hz;
    f[idx(42)] = p.mode42.frequency_hz;
    f[idx(130)] = p.array_max_hz;
    f[idx(131)] = p.primary_min_hz;
    f[idx(150)] = p.mode150.frequency_hz;
    f[idx(153)] = p.mode153.frequency_hz;
    f[idx(155)] = p.mode155.frequency_hz;
    f[idx(655)] = p.primary_max_hz;
    for (a, b) in [
        (22, 42),
        (42, 130),
        (131, 150),
        (150, 153),
        (153, 155),
        (155, 655),
    ] {
        fill_segment(&mut f, idx(a), idx(b), &mut rng);
    }

    let mut shapes = vec![[0.0; N_SLOTS]; N_MODES];
    for (k, m) in APPENDAGE_MODES.iter().enumerate() {
        let a = &p.appendage_modes[k];
        shapes[idx(*m)] = hub_shape(a.roll, a.pitch, a.yaw);
    }
    shapes[idx(22)] = key_shape(&p.mode22);
    shapes[idx(23)] = hub_shape(p.mode23.roll, p.mode23.pitch, p.mode23.yaw);
    shapes[idx(42)] = key_shape(&p.mode42);
    let (cr, cy) = (p.ceres_hf_participation_roll, p.ceres_hf_participation_yaw);
    shapes[idx(150)] = hf_shape(&p.mode150, cr, cy);
    shapes[idx(153)] = hf_shape(&p.mode153, cr, cy);
    shapes[idx(155)] = hf_shape(&p.mode155, cr, cy);

    // Background array modes: hub coefficients (quasi-rigid bus), envelope sqrt(f22/f).
    let f22 = p.mode22.frequency_hz;
    for m in SOLAR_ARRAY_MODES.0..=SOLAR_ARRAY_MODES.1 {
        if matches!(m, 22 | 23 | 42) {
            continue;
        }
        let env = (f22 / f[idx(m)]).sqrt();
        let roll = p.array_background_roll * env * rng.symmetric();
        let pitch = p.array_background_pitch * env * rng.symmetric();
        let yaw = p.array_background_yaw * env * rng.symmetric();
        shapes[idx(m)] = hub_shape(roll, pitch, yaw);
    }
    // Background primary modes: local coefficients, envelope sqrt(30 Hz/f); roll weak
    // in the truss bending modes below the platform torsion onset; the wheels share
    // 70 % of the NAVBASE coefficient (the same equipment module).
    for m in PRIMARY_MODES.0..=PRIMARY_MODES.1 {
        if matches!(m, 150 | 153 | 155) {
            continue;
        }
        let fm = f[idx(m)];
        let env = (30.0 / fm).sqrt();
        let roll_scale = if fm < p.primary_torsion_onset_hz {
            p.primary_bending_roll_factor
        } else {
            1.0
        };
        let amp = [
            p.primary_background_roll * roll_scale,
            p.primary_background_bending,
            p.primary_background_bending,
        ];
        let mut s = [0.0; N_SLOTS];
        for (k, v) in s.iter_mut().enumerate().take(N_ROT_SLOTS) {
            *v = amp[SLOT_AXIS[k]] * env * rng.symmetric();
        }
        for a in 0..3 {
            s[S_RW + a] = 0.7 * s[S_NAV + a] + 0.3 * s[S_RW + a];
        }
        shapes[idx(m)] = s;
    }
    (f, shapes)
}

/// A consistency bound of [`check_bounds`] at one DOF.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundCheck {
    /// Which bound: `hub` (modes 1-130) or `local` (all spacecraft modes).
    pub bound: &'static str,
    /// The DOF location and axis, e.g. `ceres roll`.
    pub dof: &'static str,
    /// `sum phi^2` over the modes the bound covers, 1/(kg m^2).
    pub sum_sq: f64,
    /// The limit `1/I_hub` or `1/J_local`, 1/(kg m^2).
    pub limit: f64,
}

impl BoundCheck {
    /// Whether the bound holds.
    pub fn holds(&self) -> bool {
        self.sum_sq <= self.limit
    }
}

/// Evaluates both consistency bounds (see the module docs) at every rotation DOF of a
/// model built from `p`: the hub (effective-inertia) bound over modes 1-130 and the
/// local sum rule over all spacecraft modes.
pub fn check_bounds(p: &EosA1Params) -> Result<Vec<BoundCheck>> {
    check_params(p)?;
    let mp = mass_properties(p);
    let (_, mut shapes) = frequencies_and_shapes(p);
    for a in 0..3 {
        shapes[3 + a] = hub_shape(
            if a == 0 {
                1.0 / mp.inertia[0].sqrt()
            } else {
                0.0
            },
            if a == 1 {
                1.0 / mp.inertia[1].sqrt()
            } else {
                0.0
            },
            if a == 2 {
                1.0 / mp.inertia[2].sqrt()
            } else {
                0.0
            },
        );
    }
    let mut out = Vec::new();
    for k in 0..N_ROT_SLOTS {
        let hub: f64 = shapes[..SOLAR_ARRAY_MODES.1]
            .iter()
            .map(|s| s[k] * s[k])
            .sum();
        out.push(BoundCheck {
            bound: "hub",
            dof: SLOT_NAME[k],
            sum_sq: hub,
            limit: 1.0 / mp.hub_inertia[SLOT_AXIS[k]],
        });
    }
    for k in 0..N_ROT_SLOTS {
        let all: f64 = shapes.iter().map(|s| s[k] * s[k]).sum();
        out.push(BoundCheck {
            bound: "local",
            dof: SLOT_NAME[k],
            sum_sq: all,
            limit: 1.0 / LOCAL_INERTIA[k],
        });
    }
    Ok(out)
}

/// Generates the reference model and its metadata (every parameter, plus the derived
/// `inertia_roll/pitch/yaw`, `hub_inertia_*`, `cg_offset_y_m` and the mode groups).
/// Deterministic bit for bit: only `+ - * /` and `sqrt` are used.
pub fn generate(p: &EosA1Params) -> Result<(ModalModel, BTreeMap<String, toml::Value>)> {
    let checks = check_bounds(p)?;
    if let Some(c) = checks.iter().find(|c| !c.holds()) {
        let what = match c.bound {
            "hub" => "the implied appendage effective inertia exceeds the appendages' inertia",
            _ => "the inverse-mass sum exceeds that of the equipment lumped there",
        };
        return Err(Error::input(
            format!("eos_a1 parameters: {} bound at {}", c.bound, c.dof),
            format!("sum phi^2 = {:.6e} > {:.6e}: {what}", c.sum_sq, c.limit),
        ));
    }
    let mp = mass_properties(p);
    let (f_hz, mut shapes) = frequencies_and_shapes(p);
    for a in 0..3 {
        shapes[a][S_CG + a] = 1.0 / mp.mass.sqrt();
        let mut rot = [0.0; 3];
        rot[a] = 1.0 / mp.inertia[a].sqrt();
        shapes[3 + a] = hub_shape(rot[0], rot[1], rot[2]);
    }

    let n = N_MODES;
    let mut phi_in = DMatrix::zeros(INPUTS.len(), n);
    let mut phi_out = DMatrix::zeros(OUTPUTS.len(), n);
    let is_gimbal = |i: usize| (6..17).contains(&i);
    for (i, s) in shapes.iter().enumerate() {
        if is_gimbal(i) {
            continue;
        }
        // Inputs: torques at the mounts; the CERES gimbal torques react on the mount.
        let col_in = [
            s[S_MODIS],
            s[S_AMSU],
            s[S_MLS],
            s[S_RW],
            s[S_RW + 1],
            s[S_RW + 2],
            -s[S_CERES_ROLL],
            -s[S_CERES_YAW],
        ];
        for (r, v) in col_in.iter().enumerate() {
            phi_in[(r, i)] = *v;
        }
        // Outputs: relative gimbal angles are 0 in spacecraft modes; LOS = base.
        let col_out = [
            s[S_CERES_ROLL],
            s[S_CERES_YAW],
            0.0,
            0.0,
            s[S_CERES_ROLL],
            s[S_CERES_YAW],
            s[S_NAV],
            s[S_NAV + 1],
            s[S_NAV + 2],
            s[S_CG],
            s[S_CG + 1],
            s[S_CG + 2],
        ];
        for (r, v) in col_out.iter().enumerate() {
            phi_out[(r, i)] = *v;
        }
    }
    // Gimbal modes: 1/sqrt(J) at the relative angle (and the LOS), the motor torque row.
    let g_roll = 1.0 / p.ceres_mirror_inertia_roll.sqrt();
    let g_yaw = 1.0 / p.ceres_mirror_inertia_yaw.sqrt();
    let (i7, i8) = (MODE_CERES_GIMBAL_ROLL - 1, MODE_CERES_GIMBAL_YAW - 1);
    phi_in[(6, i7)] = g_roll;
    phi_out[(2, i7)] = g_roll;
    phi_out[(4, i7)] = g_roll;
    phi_in[(7, i8)] = g_yaw;
    phi_out[(3, i8)] = g_yaw;
    phi_out[(5, i8)] = g_yaw;
    let g_other = 1.0 / p.other_gimbal_inertia.sqrt();
    for k in 0..9 {
        phi_out[(12 + k, 8 + k)] = g_other;
    }

    let two_pi = 2.0 * std::f64::consts::PI;
    let model = ModalModel {
        name: "EOS A-1 class reference model (mmcsim eos_a1 v2)".into(),
        omega: f_hz.iter().map(|f| two_pi * f).collect(),
        zeta: vec![p.damping; n],
        inputs: INPUTS
            .iter()
            .map(|(name, d)| Dof {
                name: name.to_string(),
                unit: "N*m".into(),
                description: d.to_string(),
            })
            .collect(),
        outputs: OUTPUTS
            .iter()
            .map(|(name, unit, d)| Dof {
                name: name.to_string(),
                unit: unit.to_string(),
                description: d.to_string(),
            })
            .collect(),
        phi_in,
        phi_out,
    };
    model.validate("eos_a1 generator")?;
    Ok((model, metadata(p, &mp)?))
}

fn metadata(p: &EosA1Params, mp: &MassProperties) -> Result<BTreeMap<String, toml::Value>> {
    use toml::Value;
    let mut meta = BTreeMap::new();
    match Value::try_from(p) {
        Ok(Value::Table(t)) => meta.extend(t),
        Ok(_) => unreachable!("a struct serialises to a table"),
        Err(e) => {
            return Err(Error::input(
                "eos_a1 parameters",
                format!("cannot be stored as TOML: {e}"),
            ))
        }
    }
    let f = Value::Float;
    let ints = |v: &[usize]| Value::Array(v.iter().map(|&i| Value::Integer(i as i64)).collect());
    meta.insert(
        "generator".into(),
        Value::String("mmcsim::model::eos_a1".into()),
    );
    meta.insert("generator_version".into(), Value::Integer(2));
    for (a, name) in ["roll", "pitch", "yaw"].iter().enumerate() {
        meta.insert(format!("inertia_{name}"), f(mp.inertia[a]));
        meta.insert(format!("hub_inertia_{name}"), f(mp.hub_inertia[a]));
    }
    meta.insert("cg_x_m".into(), f(mp.cg[0]));
    meta.insert("cg_y_m".into(), f(mp.cg[1]));
    meta.insert(
        "mode_ceres_gimbal_roll".into(),
        Value::Integer(MODE_CERES_GIMBAL_ROLL as i64),
    );
    meta.insert(
        "mode_ceres_gimbal_yaw".into(),
        Value::Integer(MODE_CERES_GIMBAL_YAW as i64),
    );
    meta.insert("group_rigid".into(), ints(&[1, 6]));
    meta.insert("group_gimbal".into(), ints(&[7, 17]));
    meta.insert(
        "group_solar_array".into(),
        ints(&[SOLAR_ARRAY_MODES.0, SOLAR_ARRAY_MODES.1]),
    );
    meta.insert(
        "group_primary_structure".into(),
        Value::Array(vec![
            ints(&[18, 21]),
            ints(&[PRIMARY_MODES.0, PRIMARY_MODES.1]),
        ]),
    );
    meta.insert("key_modes".into(), ints(&KEY_MODES));
    Ok(meta)
}

/// Recovers the generator parameters from a model's metadata (as written by
/// [`generate`]), ignoring the derived entries. Fields that are absent take their defaults.
pub fn params_from_metadata(meta: &BTreeMap<String, toml::Value>) -> Result<EosA1Params> {
    let keys = match toml::Value::try_from(EosA1Params::default()) {
        Ok(toml::Value::Table(t)) => t.keys().cloned().collect::<Vec<_>>(),
        _ => unreachable!("the default parameters serialise to a table"),
    };
    let mut table = toml::Table::new();
    for k in keys {
        if let Some(v) = meta.get(&k) {
            table.insert(k, v.clone());
        }
    }
    toml::Value::Table(table).try_into().map_err(|e| {
        Error::input(
            "model metadata",
            format!("not EOS A-1 generator parameters: {e}"),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> (ModalModel, BTreeMap<String, toml::Value>) {
        generate(&EosA1Params::default()).expect("default parameters generate")
    }

    fn out(m: &ModalModel, name: &str) -> usize {
        m.output_index(name).unwrap()
    }

    fn inp(m: &ModalModel, name: &str) -> usize {
        m.input_index(name).unwrap()
    }

    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        // First outputs of Vigna's splitmix64.c from state 0 (independent published values).
        let mut r = ModelRng::new(0);
        assert_eq!(r.0.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.0.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.0.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn counts_and_groups() {
        let (m, _) = model();
        assert_eq!(m.n_modes(), 655);
        let w = &m.omega;
        // 6 rigid + 11 gimbal modes at exactly zero, nothing else at zero.
        assert_eq!(m.rigid_modes(), (0..17).collect::<Vec<_>>());
        let f = m.frequencies_hz();
        let array: Vec<f64> = f[21..130].to_vec();
        let primary: Vec<f64> = f[17..21].iter().chain(&f[130..655]).copied().collect();
        assert_eq!(array.len(), 109);
        assert_eq!(primary.len(), 529);
        assert_eq!(17 + array.len() + primary.len(), 655);
        assert!(
            array.iter().all(|&x| (0.2..=3.0).contains(&x)),
            "array modes within 0.2-3 Hz"
        );
        assert!(
            f[130..].iter().all(|&x| x > 3.0 && x <= 150.0),
            "primary modes above the array, <= 150 Hz"
        );
        assert!(
            f[17..21].iter().all(|&x| x > 0.0 && x < f[21]),
            "appendage modes below the array fundamental"
        );
        // Strictly increasing within each group, and (by construction) globally.
        for g in [&array, &primary] {
            assert!(g.windows(2).all(|p| p[1] > p[0]));
        }
        assert!(w[17..].windows(2).all(|p| p[1] > p[0]));
        assert!(m.zeta.iter().all(|&z| z == 0.0015));
    }

    #[test]
    fn named_frequencies_are_pinned_exactly() {
        let (m, _) = model();
        let two_pi = 2.0 * std::f64::consts::PI;
        for (mode, hz) in [
            (22, 0.208),
            (42, 1.009),
            (150, 31.629),
            (153, 33.613),
            (155, 36.123),
        ] {
            assert_eq!(m.omega[mode - 1], two_pi * hz, "mode {mode}");
        }
    }

    #[test]
    fn first_cantilever_mode_carries_most_of_the_rotary_inertia() {
        // Independent truth for MODE22_ROLL_FRACTION: the Euler-Bernoulli first mode of a
        // uniform cantilever, phi(s) = cosh bs - cos bs - sigma (sinh bs - sin bs), b = 1.8751,
        // projected on the rigid rotation y = y_root + s by Simpson's rule (2000 panels:
        // error far below the 1e-3 the assertions need).
        let fraction = |root: f64| {
            let b: f64 = 1.875_104_068_711_961;
            let sigma = (b.cosh() + b.cos()) / (b.sinh() + b.sin());
            let n = 2000;
            let (mut yp, mut pp, mut yy) = (0.0, 0.0, 0.0);
            for i in 0..=n {
                let s = i as f64 / n as f64;
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                let phi = (b * s).cosh() - (b * s).cos() - sigma * ((b * s).sinh() - (b * s).sin());
                let y = root + s;
                yp += w * y * phi;
                pp += w * phi * phi;
                yy += w * y * y;
            }
            yp * yp / (pp * yy)
        };
        // Published values of the root-axis case: effective rotary inertia 97.1 %.
        assert!((fraction(0.0) - 0.971).abs() < 1e-3, "{}", fraction(0.0));
        let p = EosA1Params::default();
        let mp = mass_properties(&p);
        let root = (p.array_root_m + mp.cg[1]) / p.array_span_m;
        let f = fraction(root);
        assert!(
            f > MODE22_ROLL_FRACTION && f < MODE22_ROLL_FRACTION + 0.02,
            "{root} {f}"
        );
        // And the default mode 22 is that share, through the single-mode formula.
        let b = p.mode22.ceres_base_roll;
        let i = mp.inertia[0];
        let i_e = b * b * i * i / (1.0 + b * b * i);
        let share = i_e / mp.appendage_inertia()[0];
        assert!((share - MODE22_ROLL_FRACTION).abs() < 1e-12, "{share}");
    }

    #[test]
    fn mass_properties_match_a_brute_force_inertia_tensor() {
        // Independent truth: the full 3x3 tensor about the CG, summed body by body from
        // each body's own tensor plus m (|d|^2 1 - d d^T), with the CG found separately.
        use nalgebra::{Matrix3, Vector3};
        let p = EosA1Params::default();
        let mp = mass_properties(&p);
        let bus = p.mass_kg - p.array_mass_kg - p.appendage_mass_kg;
        let (r, l) = (1.5, 11.6);
        let x_a = mp.array_centroid[0];
        let bodies = [
            (
                bus,
                Vector3::zeros(),
                Matrix3::from_diagonal(&Vector3::new(
                    0.5 * bus * r * r,
                    bus * (3.0 * r * r + l * l) / 12.0,
                    bus * (3.0 * r * r + l * l) / 12.0,
                )),
            ),
            (
                1300.0,
                Vector3::new(x_a, -9.5, 0.0),
                Matrix3::from_diagonal(&Vector3::new(
                    1300.0 * 225.0 / 12.0,
                    1300.0 * 25.0 / 12.0,
                    1300.0 * 250.0 / 12.0,
                )),
            ),
            (200.0, Vector3::new(8.0, 0.0, 0.0), Matrix3::zeros()),
        ];
        let mass: f64 = bodies.iter().map(|b| b.0).sum();
        let cg = bodies
            .iter()
            .fold(Vector3::zeros(), |acc, b| acc + b.1 * b.0)
            / mass;
        let mut tensor = Matrix3::zeros();
        for (m, pos, own) in &bodies {
            let d = pos - cg;
            tensor += own + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
        }
        // Summation order differs: agreement to 1e-12 relative (rounding only).
        for a in 0..3 {
            assert!(
                (tensor[(a, a)] - mp.inertia[a]).abs() <= 1e-12 * mp.inertia[a],
                "axis {a}"
            );
        }
        // Principal axes aligned: products of inertia vanish (to rounding of ~1e5 terms).
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            assert!(
                tensor[(i, j)].abs() < 1e-9 * mp.inertia[0],
                "I_{i}{j} = {}",
                tensor[(i, j)]
            );
        }
        assert!((cg.x - mp.cg[0]).abs() < 1e-15 && (cg.y - mp.cg[1]).abs() < 1e-15);
        assert!((mp.hub_inertia[0] - (0.5 * bus * r * r + bus * cg.y * cg.y)).abs() < 1e-9);
        // Order of magnitude the ACS design expects (roll ~1.5e5, pitch/yaw ~2-3e5 kg m^2).
        assert!(
            mp.inertia[0] > 1.2e5 && mp.inertia[0] < 1.8e5,
            "roll {}",
            mp.inertia[0]
        );
    }

    #[test]
    fn rigid_shapes_come_from_the_mass_properties() {
        let (m, meta) = model();
        let mp = mass_properties(&EosA1Params::default());
        for a in 0..3 {
            let t = m.phi_out[(out(&m, ["cg_x", "cg_y", "cg_z"][a]), a)];
            // Mass normalisation: phi^2 * M = 1 to rounding.
            assert!((t * t * mp.mass - 1.0).abs() < 1e-14);
            // A translation mode has no rotation anywhere and no torque participation.
            for r in 0..m.phi_in.nrows() {
                assert_eq!(m.phi_in[(r, a)], 0.0);
            }
        }
        let roll_out = ["ceres_base_roll", "ceres_los_roll", "navbase_roll"];
        let roll_in = [
            "modis_t_roll_torque",
            "amsu_roll_torque",
            "mls_roll_torque",
            "rw_torque_roll",
        ];
        let c = 1.0 / mp.inertia[0].sqrt();
        for name in roll_out {
            assert_eq!(m.phi_out[(out(&m, name), 3)], c, "{name}");
        }
        for name in roll_in {
            assert_eq!(m.phi_in[(inp(&m, name), 3)], c, "{name}");
        }
        assert_eq!(m.phi_in[(inp(&m, "ceres_gimbal_roll_torque"), 3)], -c);
        assert_eq!(m.phi_out[(out(&m, "ceres_gimbal_roll"), 3)], 0.0);
        assert_eq!(m.phi_out[(out(&m, "navbase_pitch"), 3)], 0.0);
        assert_eq!(
            m.phi_out[(out(&m, "navbase_pitch"), 4)],
            1.0 / mp.inertia[1].sqrt()
        );
        assert_eq!(
            m.phi_out[(out(&m, "ceres_base_yaw"), 5)],
            1.0 / mp.inertia[2].sqrt()
        );
        assert_eq!(
            m.phi_in[(inp(&m, "ceres_gimbal_yaw_torque"), 5)],
            -1.0 / mp.inertia[2].sqrt()
        );
        // Metadata carries the inertias the ACS design reads.
        for (a, k) in ["inertia_roll", "inertia_pitch", "inertia_yaw"]
            .iter()
            .enumerate()
        {
            assert_eq!(meta[*k].as_float(), Some(mp.inertia[a]));
        }
        // The rigid rotation response to a torque is the Euler equation: for a unit roll
        // torque at MODIS-T the sum over rigid modes of phi_in phi_out is 1/I_roll.
        let g: f64 = (0..6)
            .map(|i| {
                m.phi_in[(inp(&m, "modis_t_roll_torque"), i)]
                    * m.phi_out[(out(&m, "navbase_roll"), i)]
            })
            .sum();
        assert!((g * mp.inertia[0] - 1.0).abs() < 1e-14);
    }

    #[test]
    fn gimbal_modes_follow_the_relative_angle_formulation() {
        let p = EosA1Params::default();
        let (m, meta) = model();
        let (gr, gy) = (
            1.0 / p.ceres_mirror_inertia_roll.sqrt(),
            1.0 / p.ceres_mirror_inertia_yaw.sqrt(),
        );
        let (i7, i8) = (6, 7);
        let t_roll = inp(&m, "ceres_gimbal_roll_torque");
        let t_yaw = inp(&m, "ceres_gimbal_yaw_torque");
        // Gimbal modes: 1/sqrt(J_m) at the torque, relative angle and LOS; 0 elsewhere.
        for (i, row_t, g, rel, los) in [
            (i7, t_roll, gr, "ceres_gimbal_roll", "ceres_los_roll"),
            (i8, t_yaw, gy, "ceres_gimbal_yaw", "ceres_los_yaw"),
        ] {
            assert_eq!(m.omega[i], 0.0);
            for r in 0..m.phi_in.nrows() {
                assert_eq!(m.phi_in[(r, i)], if r == row_t { g } else { 0.0 });
            }
            for r in 0..m.phi_out.nrows() {
                let want = if r == out(&m, rel) || r == out(&m, los) {
                    g
                } else {
                    0.0
                };
                assert_eq!(m.phi_out[(r, i)], want);
            }
            // J_m r'' = tau: the relative-angle gain phi_in * phi_out is 1/J_m.
            assert!((m.phi_in[(row_t, i)] * m.phi_out[(out(&m, rel), i)] - g * g).abs() < 1e-15);
        }
        // Every spacecraft mode: torque row = -base, LOS = base, relative angle = 0.
        for i in (0..655).filter(|i| !(6..17).contains(i)) {
            for (t, base, rel, los) in [
                (
                    t_roll,
                    "ceres_base_roll",
                    "ceres_gimbal_roll",
                    "ceres_los_roll",
                ),
                (t_yaw, "ceres_base_yaw", "ceres_gimbal_yaw", "ceres_los_yaw"),
            ] {
                let b = m.phi_out[(out(&m, base), i)];
                assert_eq!(m.phi_in[(t, i)], -b, "mode {}", i + 1);
                assert_eq!(m.phi_out[(out(&m, los), i)], b);
                assert_eq!(m.phi_out[(out(&m, rel), i)], 0.0);
            }
        }
        // Other scan elements: their own angle only.
        for k in 0..9 {
            let i = 8 + k;
            let name = format!("gimbal_{:02}_angle", i + 1);
            for r in 0..m.phi_out.nrows() {
                let want = if r == out(&m, &name) {
                    1.0 / p.other_gimbal_inertia.sqrt()
                } else {
                    0.0
                };
                assert_eq!(m.phi_out[(r, i)], want);
            }
            assert!((0..m.phi_in.nrows()).all(|r| m.phi_in[(r, i)] == 0.0));
        }
        assert_eq!(meta["ceres_mirror_inertia_roll"].as_float(), Some(1.2));
        assert_eq!(meta["ceres_mirror_inertia_yaw"].as_float(), Some(2.4));
        assert_eq!(meta["mode_ceres_gimbal_roll"].as_integer(), Some(7));
    }

    #[test]
    fn collocated_rows_agree_and_low_modes_move_the_bus_rigidly() {
        let (m, _) = model();
        let (nav_r, rw_r) = (out(&m, "navbase_roll"), inp(&m, "rw_torque_roll"));
        let (ceres_r, amsu) = (out(&m, "ceres_base_roll"), inp(&m, "amsu_roll_torque"));
        // Modes 18-130 except the explicit key modes: one hub value per axis at every bus DOF.
        for i in 17..130 {
            if matches!(i + 1, 22 | 42) {
                continue;
            }
            let v = m.phi_out[(nav_r, i)];
            assert_eq!(m.phi_in[(rw_r, i)], v);
            assert_eq!(m.phi_out[(ceres_r, i)], v);
            assert_eq!(m.phi_in[(amsu, i)], v);
        }
    }

    #[test]
    fn effective_inertia_bounds_hold_with_margin_where_meaningful() {
        let p = EosA1Params::default();
        let checks = check_bounds(&p).unwrap();
        assert_eq!(checks.len(), 22);
        for c in &checks {
            assert!(c.holds(), "{c:?}");
        }
        // The hub roll bound is the tight, physical one: the implied effective inertia
        // of modes 18-130 is a large part (70-100 %) of the appendages' roll inertia.
        let mp = mass_properties(&p);
        let ceres = checks
            .iter()
            .find(|c| c.bound == "hub" && c.dof == "ceres roll")
            .unwrap();
        let implied = mp.inertia[0] - 1.0 / ceres.sum_sq;
        let app = mp.appendage_inertia()[0];
        assert!(
            implied > 0.7 * app && implied <= app,
            "implied {implied} of {app}"
        );
        // And the bound can fail: doubling mode 22 at CERES breaks it.
        let mut q = p.clone();
        q.mode22.ceres_base_roll *= 2.0;
        let e = generate(&q).unwrap_err().to_string();
        assert!(e.contains("hub bound at ceres roll"), "{e}");
    }

    #[test]
    fn the_hub_identity_behind_the_bound_holds_for_a_solved_hub_appendage_model() {
        // Independent truth: a hub (inertia I_t total) carrying 4 cantilevered modes with
        // couplings L_j (effective inertias L_j^2) and frequencies w_j. Mass matrix
        // [[I_t, L^T], [L, 1]], stiffness diag(0, w^2). nalgebra solves the free-free
        // modes; the identity says sum_i phi_hub,i^2 = 1/(I_t - sum L_j^2), and each
        // mode's implied single-mode effective inertia stays within the total.
        let it = 50_000.0;
        let l = [120.0f64, 60.0, 30.0, 10.0];
        let w = [1.3f64, 6.0, 15.0, 40.0];
        let n = 5;
        let mut mm = DMatrix::<f64>::identity(n, n);
        mm[(0, 0)] = it;
        for j in 0..4 {
            mm[(0, j + 1)] = l[j];
            mm[(j + 1, 0)] = l[j];
        }
        let mut kk = DMatrix::<f64>::zeros(n, n);
        for j in 0..4 {
            kk[(j + 1, j + 1)] = w[j] * w[j];
        }
        // Symmetric standard form: C^-1 K C^-T with M = C C^T.
        let c = mm.clone().cholesky().unwrap().l();
        let ci = c.clone().try_inverse().unwrap();
        let a = &ci * &kk * ci.transpose();
        let eig = a.symmetric_eigen();
        let phi = ci.transpose() * eig.eigenvectors; // M-orthonormal mode shapes
        let ortho = phi.transpose() * &mm * &phi;
        assert!((ortho - DMatrix::<f64>::identity(n, n)).amax() < 1e-9);
        let sum: f64 = (0..n).map(|i| phi[(0, i)] * phi[(0, i)]).sum();
        let le: f64 = l.iter().map(|x| x * x).sum();
        let want = 1.0 / (it - le);
        // Rounding of a 5x5 eigensolve with entries spanning 5e4..1: 1e-9 relative.
        assert!((sum - want).abs() < 1e-9 * want, "{sum} vs {want}");
        // The bound used by check_bounds: sum <= 1/I_hub whenever sum L^2 <= I_app.
        assert!(sum <= 1.0 / (it - le) * (1.0 + 1e-9));
    }

    #[test]
    fn deterministic_bit_for_bit_and_seed_sensitive() {
        let (a, ma) = model();
        let (b, mb) = model();
        assert_eq!(a, b);
        assert_eq!(ma, mb);
        let q = EosA1Params {
            background_seed: 7,
            ..Default::default()
        };
        let (c, _) = generate(&q).unwrap();
        assert_ne!(a.phi_out, c.phi_out, "the seed drives the background modes");
        // Key modes do not depend on the seed.
        for mode in [22usize, 42, 150, 153, 155] {
            assert_eq!(a.phi_out.column(mode - 1), c.phi_out.column(mode - 1));
            assert_eq!(a.omega[mode - 1], c.omega[mode - 1]);
        }
    }

    #[test]
    fn key_modes_dominate_the_background_at_ceres_roll() {
        let (m, _) = model();
        let r = out(&m, "ceres_base_roll");
        let key22 = m.phi_out[(r, 21)].abs();
        let hf = m.phi_out[(r, 149)].abs();
        for i in 17..655 {
            if [22usize, 42, 150, 153, 155].contains(&(i + 1)) {
                continue;
            }
            let v = m.phi_out[(r, i)].abs();
            if i < 130 {
                assert!(
                    v < 0.2 * key22,
                    "mode {} roll {v} vs mode 22 {key22}",
                    i + 1
                );
            } else {
                assert!(v < 0.35 * hf, "mode {} roll {v} vs mode 150 {hf}", i + 1);
            }
        }
    }

    #[test]
    fn params_round_trip_through_metadata() {
        let p = EosA1Params {
            ceres_mirror_inertia_roll: 2.4,
            background_seed: 99,
            ..Default::default()
        };
        let (_, meta) = generate(&p).unwrap();
        assert_eq!(params_from_metadata(&meta).unwrap(), p);
        // Partial TOML takes defaults for the rest.
        let q: EosA1Params = toml::from_str(
            r#"
damping = 0.005
[mode22]
frequency_hz = 0.2
modis_t_roll = 1e-3
amsu_roll = 1e-3
mls_roll = 1e-3
rw_roll = 1e-3
rw_pitch = 0.0
rw_yaw = 0.0
ceres_base_roll = 1e-3
ceres_base_yaw = 0.0
navbase_roll = 1e-3
navbase_pitch = 0.0
navbase_yaw = 0.0
"#,
        )
        .unwrap();
        assert_eq!(q.damping, 0.005);
        assert_eq!(q.mode22.frequency_hz, 0.2);
        assert_eq!(q.mass_kg, 15_000.0);
        assert!(
            toml::from_str::<EosA1Params>("dampng = 0.005").is_err(),
            "unknown keys are refused"
        );
    }

    #[test]
    fn bad_parameters_are_input_errors() {
        let cases: Vec<(EosA1Params, &str)> = vec![
            (
                EosA1Params {
                    mass_kg: -1.0,
                    ..Default::default()
                },
                "mass_kg",
            ),
            (
                EosA1Params {
                    damping: f64::NAN,
                    ..Default::default()
                },
                "damping",
            ),
            (
                EosA1Params {
                    array_max_hz: 4.0,
                    ..Default::default()
                },
                "primary_min_hz",
            ),
            (
                EosA1Params {
                    ceres_mirror_inertia_roll: 0.0,
                    ..Default::default()
                },
                "ceres_mirror_inertia_roll",
            ),
            (
                EosA1Params {
                    array_mass_kg: 20_000.0,
                    ..Default::default()
                },
                "mass_kg",
            ),
        ];
        for (p, field) in cases {
            let e = generate(&p).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn committed_scenario_equals_the_generator_output() {
        // scenarios/eos-a1/model is written by `mmcsim model generate eos-a1 --out scenarios/eos-a1/model`; it must be
        // exactly (bit for bit) what the generator produces with default parameters.
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/model");
        let loaded =
            crate::io::model_files::load_model(&dir).expect("scenarios/eos-a1/model loads");
        let (m, meta) = model();
        assert_eq!(
            loaded.model, m,
            "regenerate with `mmcsim model generate eos-a1 --out scenarios/eos-a1/model`"
        );
        assert_eq!(loaded.metadata, meta);
        assert_eq!(
            params_from_metadata(&loaded.metadata).unwrap(),
            EosA1Params::default()
        );
    }
}
