//! Import of NASTRAN normal-modes results (F06 printed output or punch file) into
//! a [`ModalModel`].
//!
//! ```text
//! results (.f06 | .pch) ──> eigenvalue table + eigenvectors of every printed point
//! DOFS.toml ──────────────> which grid components become named inputs and outputs
//! --damping ──────────────> zeta per mode
//!                           └─> ModalModel (+ provenance metadata, + ImportReport)
//! ```
//!
//! * The file type is detected from the content, not the extension.
//! * Shapes are divided by the square root of each mode's generalized mass, so the
//!   model is mass-normalised whatever normalisation the run used (`NORM=MAX`
//!   prints a unit maximum and a generalized mass that is not 1). A punch file has
//!   no generalized masses: its shapes are taken as mass-normalised (NASTRAN's
//!   default `NORM=MASS`) unless the F06 of the same run supplies them
//!   ([`ImportOptions::generalized_mass_from`]).
//! * The table is checked against the identity `omega^2 = K_gen / M_gen`; modes that
//!   disagree by more than [`ImportOptions::stiffness_rtol`] are reported.
//! * Eigenvalues within [`ImportOptions::rigid_tolerance_hz`] of zero (solvers print
//!   tiny positive or negative values for rigid-body modes) become `omega = 0`
//!   exactly; a negative eigenvalue beyond it is an error.
//! * Grids printed in a local output coordinate system (GRID CD != 0), and points
//!   the bulk data echo does not list (aerodynamic boxes), are reported, not mixed
//!   silently; so are complex eigenvector blocks the import skips.
//!
//! Every problem with the input is an [`Error::Input`] naming the file and line
//! (`RESULTS.f06:1234: ...`, `DOFS.toml:12: ...`). [`import_to_dir`] writes
//! nothing unless the import succeeds, and writes atomically.

mod damping;
mod dofs;
mod f06;
mod fields;
mod punch;
mod results;

pub use damping::{DampingSpec, ModeRange};
pub use dofs::{component_name, DofBinding, DofsFile, COMPONENTS};
pub use results::SourceFormat;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

use self::fields::ranges;
use self::results::{EigenRow, ModalResults, ModeShape, PointKind};
use crate::error::{Error, Result};
use crate::io::model_files::save_model;
use crate::model::{Dof, DofKind, ModalModel};

/// Options of an import.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// Modes whose `|f| = sqrt(|lambda|) / 2 pi` is at most this many Hz are rigid-body
    /// modes: `omega = 0` exactly. Default 0.01 Hz: solvers print rigid-body modes
    /// between about 1e-8 and 1e-3 Hz, while spacecraft and aircraft structures have
    /// no flexible mode below 0.1 Hz.
    pub rigid_tolerance_hz: f64,
    /// Relative tolerance of the check `eigenvalue = K_gen / M_gen`. Default `1e-5`:
    /// the F06 prints 7 significant digits, so the printed quotient is good to about
    /// `1.5e-6`; a larger gap is a real disagreement.
    pub stiffness_rtol: f64,
    /// Model name; default: `name` in DOFS.toml, else the job title, else the file name.
    pub name: Option<String>,
    /// Subcase to import when the file holds several.
    pub subcase: Option<u32>,
    /// For a punch file: an F06 of the same run whose REAL EIGENVALUES table gives
    /// the generalized masses (and stiffnesses) the punch file lacks.
    pub generalized_mass_from: Option<PathBuf>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            rigid_tolerance_hz: 0.01,
            stiffness_rtol: 1e-5,
            name: None,
            subcase: None,
            generalized_mass_from: None,
        }
    }
}

/// A mode whose eigenvalue disagrees with `K_gen / M_gen`.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessMismatch {
    /// Mode number as printed.
    pub mode: u32,
    /// Printed eigenvalue, (rad/s)^2.
    pub eigenvalue: f64,
    /// Printed generalized stiffness.
    pub generalized_stiffness: f64,
    /// Printed generalized mass.
    pub generalized_mass: f64,
    /// Line of the table row.
    pub line: usize,
}

/// How the shapes were brought to unit generalized mass.
#[derive(Debug, Clone, PartialEq)]
pub enum Normalisation {
    /// Every generalized mass was 1 (to 1e-6): the shapes were already mass-normalised.
    AlreadyUnit,
    /// Shapes divided by `sqrt(M_gen)` of their mode; `modes` of them had `M_gen != 1`.
    Divided {
        /// Smallest generalized mass.
        min_mass: f64,
        /// Largest generalized mass.
        max_mass: f64,
        /// Number of modes whose generalized mass was not 1.
        modes: usize,
    },
    /// No generalized masses were available (punch file): shapes taken as mass-normalised.
    Assumed,
}

/// What an import found and did: printed by the CLI, kept for tests.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The results file.
    pub source: PathBuf,
    /// Its kind.
    pub format: SourceFormat,
    /// Solver banner from the page headers, where visible.
    pub solver: Option<String>,
    /// Job title.
    pub title: Option<String>,
    /// Subcase imported, where the file labels one.
    pub subcase: Option<u32>,
    /// Modes imported.
    pub modes: usize,
    /// Points (grid and scalar) printed in each eigenvector.
    pub points: usize,
    /// Mode numbers found to be rigid-body modes (set to `omega = 0`).
    pub rigid_modes: Vec<u32>,
    /// The rigid-body tolerance used, Hz.
    pub rigid_tolerance_hz: f64,
    /// Lowest and highest flexible frequency, Hz.
    pub flexible_range_hz: Option<(f64, f64)>,
    /// The normalisation applied.
    pub normalisation: Normalisation,
    /// Modes that fail `eigenvalue = K_gen / M_gen`.
    pub stiffness_mismatches: Vec<StiffnessMismatch>,
    /// The tolerance of that check.
    pub stiffness_rtol: f64,
    /// Whether the table had generalized stiffnesses to check at all.
    pub stiffness_checked: bool,
    /// Output coordinate system findings for the bound grids and the file.
    pub coordinate_warnings: Vec<String>,
    /// Everything else worth knowing (complex blocks skipped, near-rigid modes, ...).
    pub warnings: Vec<String>,
    /// One line per DOF: `name <- grid 1 R2 (input, N*m)`.
    pub bindings: Vec<String>,
    /// The damping applied.
    pub damping: String,
}

impl ImportReport {
    /// The report as lines of text.
    pub fn lines(&self) -> Vec<String> {
        let mut l = Vec::new();
        let mut src = format!("read {} ({}", self.source.display(), self.format);
        if let Some(s) = &self.solver {
            src.push_str(&format!(", {s}"));
        }
        src.push(')');
        if let Some(t) = &self.title {
            src.push_str(&format!(": {t}"));
        }
        l.push(src);
        let sub = self
            .subcase
            .map(|s| format!(", subcase {s}"))
            .unwrap_or_default();
        l.push(format!(
            "modes: {} imported{sub}, {} points in each eigenvector",
            self.modes, self.points
        ));
        if self.rigid_modes.is_empty() {
            l.push(format!(
                "rigid-body modes: none (tolerance {} Hz)",
                self.rigid_tolerance_hz
            ));
        } else {
            let list: Vec<String> = self.rigid_modes.iter().map(|m| m.to_string()).collect();
            l.push(format!(
                "rigid-body modes: {} (modes {}; |f| <= {} Hz), set to omega = 0",
                self.rigid_modes.len(),
                list.join(", "),
                self.rigid_tolerance_hz
            ));
        }
        match self.flexible_range_hz {
            Some((a, b)) => l.push(format!(
                "flexible modes: {}, {a:.6} Hz to {b:.6} Hz",
                self.modes - self.rigid_modes.len()
            )),
            None => l.push("flexible modes: none".into()),
        }
        l.push(match &self.normalisation {
            Normalisation::AlreadyUnit => "normalisation: generalized masses are 1, shapes already mass-normalised".into(),
            Normalisation::Divided { min_mass, max_mass, modes } => format!(
                "normalisation: shapes divided by sqrt(generalized mass) ({modes} modes with mass != 1, from {min_mass:e} to {max_mass:e})"
            ),
            Normalisation::Assumed => {
                "normalisation: none available (punch file), shapes taken as mass-normalised".into()
            }
        });
        if !self.stiffness_checked {
            l.push("stiffness identity: not checked (no generalized stiffness in the file)".into());
        } else if self.stiffness_mismatches.is_empty() {
            l.push(format!(
                "stiffness identity: eigenvalue = K_gen / M_gen for every mode (relative tolerance {:e})",
                self.stiffness_rtol
            ));
        } else {
            l.push(format!(
                "stiffness identity: {} mode(s) disagree beyond {:e}:",
                self.stiffness_mismatches.len(),
                self.stiffness_rtol
            ));
            for m in &self.stiffness_mismatches {
                l.push(format!(
                    "  mode {} (line {}): eigenvalue {:e}, K_gen / M_gen = {:e} / {:e} = {:e}",
                    m.mode,
                    m.line,
                    m.eigenvalue,
                    m.generalized_stiffness,
                    m.generalized_mass,
                    m.generalized_stiffness / m.generalized_mass
                ));
            }
        }
        l.push(format!("damping: {}", self.damping));
        l.push(format!("DOFs: {}", self.bindings.len()));
        for b in &self.bindings {
            l.push(format!("  {b}"));
        }
        for w in &self.coordinate_warnings {
            l.push(format!("coordinate systems: {w}"));
        }
        for w in &self.warnings {
            l.push(format!("warning: {w}"));
        }
        l
    }
}

impl fmt::Display for ImportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for line in self.lines() {
            writeln!(f, "{line}")?;
        }
        Ok(())
    }
}

/// An imported model, its provenance metadata and the report.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The model (SI, rad/s, mass-normalised shapes).
    pub model: ModalModel,
    /// Provenance for the manifest's `[metadata]` table.
    pub metadata: BTreeMap<String, toml::Value>,
    /// What the import found.
    pub report: ImportReport,
}

/// Detects whether `text` is a punch file or an F06.
pub fn detect_format(text: &str) -> Option<SourceFormat> {
    let first = text.lines().find(|l| !l.trim().is_empty())?;
    if first.starts_with('$') || text.lines().take(10_000).any(|l| l.starts_with("-CONT-")) {
        return Some(SourceFormat::Punch);
    }
    if ["NASTRAN", "N A S T R A N", "E I G E N V"]
        .iter()
        .any(|k| text.contains(k))
    {
        return Some(SourceFormat::F06);
    }
    None
}

fn read_results(path: &Path) -> Result<ModalResults> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_results(&bytes, path)
}

/// The results of an F06 or punch file's bytes; `path` names it in errors.
fn parse_results(bytes: &[u8], path: &Path) -> Result<ModalResults> {
    // Listings sometimes carry Latin-1 bytes (copyright signs); they matter nowhere.
    let text = String::from_utf8_lossy(bytes).into_owned();
    if text.trim().is_empty() {
        return Err(Error::input(
            format!("{}:1", path.display()),
            "the file is empty: expected a NASTRAN F06 or punch file of a normal-modes run",
        ));
    }
    let r = match detect_format(&text) {
        Some(SourceFormat::F06) => f06::parse(&text, path)?,
        Some(SourceFormat::Punch) => punch::parse(&text, path)?,
        None => {
            return Err(Error::input(
                format!("{}:1", path.display()),
                "is neither a NASTRAN F06 (printed output) nor a NASTRAN punch file",
            ))
        }
    };
    Ok(r)
}

/// Chooses the subcase: the one asked for, or the only one there is.
fn choose_subcase(r: &ModalResults, path: &Path, asked: Option<u32>) -> Result<Option<u32>> {
    let labels: BTreeSet<u32> = r
        .table
        .iter()
        .filter_map(|row| row.subcase)
        .chain(r.shapes.keys().filter_map(|k| k.0))
        .collect();
    let list = || {
        labels
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    match asked {
        Some(s) if labels.contains(&s) || labels.is_empty() && s == 1 => Ok(Some(s)),
        Some(s) => Err(Error::input(
            path.display().to_string(),
            if labels.is_empty() {
                format!("has no subcase labels; subcase {s} was asked for")
            } else {
                format!("has no subcase {s} (it has {})", list())
            },
        )),
        None if labels.len() > 1 => Err(Error::input(
            path.display().to_string(),
            format!(
                "holds modes of several subcases ({}): choose one with the subcase option",
                list()
            ),
        )),
        None => Ok(labels.iter().next().copied()),
    }
}

/// The eigenvalue table of the chosen subcase, one row per mode, sorted by mode.
fn table_rows(r: &ModalResults, path: &Path, subcase: Option<u32>) -> Result<Vec<EigenRow>> {
    let mut rows: BTreeMap<u32, EigenRow> = BTreeMap::new();
    for row in r
        .table
        .iter()
        .filter(|row| row.subcase.is_none() || row.subcase == subcase)
    {
        if let Some(old) = rows.get(&row.mode) {
            if old.eigenvalue != row.eigenvalue || old.generalized_mass != row.generalized_mass {
                return Err(Error::input(
                    format!("{}:{}", path.display(), row.line),
                    format!(
                        "mode {} appears again in the eigenvalue table with other values (first at line {}): \
                         the file mixes several runs or subcases",
                        row.mode, old.line
                    ),
                ));
            }
            continue;
        }
        rows.insert(row.mode, row.clone());
    }
    Ok(rows.into_values().collect())
}

/// Whether two printed eigenvalues are the same number (to print precision, or both rigid).
fn same_eigenvalue(a: f64, b: f64, rigid_lambda: f64) -> bool {
    // 7 printed digits: two printings of one value differ by at most 1e-6 relative.
    (a.abs() <= rigid_lambda && b.abs() <= rigid_lambda)
        || (a - b).abs() <= 1e-5 * a.abs().max(b.abs())
}

/// Imports the real normal modes of `results` (F06 or punch), binding the DOFs of
/// `dofs` and damping them as `damping` says.
///
/// The steps: check the options; read the results and the DOF bindings; refuse files
/// without real modes; choose the subcase and its modes; take generalized masses from a
/// companion F06; check that table and eigenvectors match; derive the frequencies (rigid-body
/// modes, the stiffness check); mass-normalise; bind the DOFs; assemble model and report.
pub fn import(
    results: &Path,
    dofs: &Path,
    damping: &DampingSpec,
    options: &ImportOptions,
) -> Result<Imported> {
    check_options(options)?;
    let res = read_results(results)?;
    let bindings = DofsFile::load(dofs)?;
    import_results(res, results, &bindings, damping, options)
}

/// [`import`] of a results file held in memory (`results` names it in errors) with DOF
/// bindings already read: what the fuzz targets call. A companion F06 named in `options`
/// is still read from its file.
pub fn import_bytes(
    bytes: &[u8],
    results: &Path,
    bindings: &DofsFile,
    damping: &DampingSpec,
    options: &ImportOptions,
) -> Result<Imported> {
    check_options(options)?;
    let res = parse_results(bytes, results)?;
    import_results(res, results, bindings, damping, options)
}

/// [`import`] once the results and the bindings are read.
fn import_results(
    res: ModalResults,
    results: &Path,
    bindings: &DofsFile,
    damping: &DampingSpec,
    options: &ImportOptions,
) -> Result<Imported> {
    let at = |line: usize| format!("{}:{line}", results.display());
    let rigid_lambda = (TWO_PI * options.rigid_tolerance_hz).powi(2);
    let mut warnings: Vec<String> = Vec::new();
    require_real_modes(&res, &at, &mut warnings)?;
    let subcase = choose_subcase(&res, results, options.subcase)?;
    let mut rows = table_rows(&res, results, subcase)?;
    if rows.is_empty() {
        let first = res.shapes.values().map(|s| s.line).min().unwrap_or(1);
        return Err(Error::input(
            at(first),
            "the eigenvalue table has no rows for these eigenvectors: the file is cut, or mixes subcases",
        ));
    }
    let shapes: BTreeMap<u32, &ModeShape> = res
        .shapes
        .iter()
        .filter(|(k, _)| k.0.is_none() || k.0 == subcase)
        .map(|(k, s)| (k.1, s))
        .collect();
    let mass_source = match &options.generalized_mass_from {
        Some(companion) => {
            let ctx = Companion {
                path: companion,
                subcase: subcase.or(options.subcase),
                rigid_lambda,
            };
            take_companion_masses(&mut rows, &res, &at, &ctx)?;
            Some(companion.clone())
        }
        None => None,
    };
    let all_points = check_shapes(&rows, &shapes, &at, rigid_lambda)?;
    let reference = shapes[&rows[0].mode];
    let freq = frequencies(&rows, options, rigid_lambda, &at, &mut warnings)?;
    let (inv_sqrt_mass, normalisation) = normalise(&rows, &at, &mut warnings)?;
    let modes = Modes {
        rows: &rows,
        shapes: &shapes,
        inv_sqrt_mass: &inv_sqrt_mass,
        all_points: &all_points,
    };
    let mut bound = bind_dofs(bindings, &res, &modes, reference, results)?;
    bound.coord.extend(file_coordinate_notes(&res, reference));

    let mode_numbers: Vec<u32> = rows.iter().map(|r| r.mode).collect();
    let zeta = damping.zetas(&freq.omega, &mode_numbers)?;
    let n = rows.len();
    let matrix = |r: &[Vec<f64>]| DMatrix::from_fn(r.len(), n, |i, j| r[i][j]);
    let model = ModalModel {
        name: model_name(options, bindings, &res, results),
        omega: freq.omega.clone(),
        zeta,
        inputs: bound.inputs,
        outputs: bound.outputs,
        phi_in: matrix(&bound.rows_in),
        phi_out: matrix(&bound.rows_out),
    };
    model.validate(&results.display().to_string())?;

    let report = ImportReport {
        source: results.to_path_buf(),
        format: res.format,
        solver: res.solver.clone(),
        title: res.title.clone(),
        subcase,
        modes: n,
        points: reference.points.len(),
        rigid_modes: freq.rigid,
        rigid_tolerance_hz: options.rigid_tolerance_hz,
        flexible_range_hz: flexible_range_hz(&freq.omega),
        normalisation,
        stiffness_mismatches: freq.mismatches,
        stiffness_rtol: options.stiffness_rtol,
        stiffness_checked: freq.stiffness_checked,
        coordinate_warnings: bound.coord,
        warnings,
        bindings: bound.lines,
        damping: damping.describe(),
    };
    let metadata = provenance(
        &report,
        bindings,
        &bindings.path,
        mass_source.as_deref(),
        &mode_numbers,
    );
    Ok(Imported {
        model,
        metadata,
        report,
    })
}

/// 2 pi.
const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

/// Checks the numeric options of an import.
fn check_options(options: &ImportOptions) -> Result<()> {
    if !(options.rigid_tolerance_hz.is_finite() && options.rigid_tolerance_hz >= 0.0) {
        return Err(Error::input(
            "rigid tolerance",
            format!(
                "must be a frequency in Hz, >= 0, got {}",
                options.rigid_tolerance_hz
            ),
        ));
    }
    if !(options.stiffness_rtol.is_finite() && options.stiffness_rtol > 0.0) {
        return Err(Error::input(
            "stiffness tolerance",
            format!(
                "must be a positive relative tolerance, got {}",
                options.stiffness_rtol
            ),
        ));
    }
    Ok(())
}

/// Real modes, or a clear refusal: a file of complex modes only, a table without
/// eigenvectors, or eigenvectors without a table (F06) are errors at their line; skipped
/// complex blocks and a missing END OF JOB are warnings.
fn require_real_modes(
    res: &ModalResults,
    at: &dyn Fn(usize) -> String,
    warnings: &mut Vec<String>,
) -> Result<()> {
    if res.shapes.is_empty() {
        if let Some((n, line, what)) = &res.complex {
            return Err(Error::input(
                at(*line),
                format!(
                    "the file holds {what}, {n} block(s), and no real normal modes: mmcsim imports the real modes \
                     of a normal-modes run (SOL 103 or SEMODES, EIGRL/EIGR); complex modes (damped or flutter \
                     solutions) have no real mass-normalised shapes"
                ),
            ));
        }
        if let Some(row) = res.table.first() {
            return Err(Error::input(
                at(row.line),
                "the REAL EIGENVALUES table has no REAL EIGENVECTOR blocks after it: request them with \
                 DISPLACEMENT(PRINT) = ALL (or a SET) in the case control",
            ));
        }
        return Err(Error::input(
            at(res.lines.max(1)),
            format!(
                "no real normal modes in this {} file: no REAL EIGENVALUES table and no real eigenvectors",
                res.format
            ),
        ));
    }
    if let Some((n, line, what)) = &res.complex {
        warnings.push(format!(
            "skipped {n} printed block(s) of {what}, the first at line {line}: only the real normal modes are imported"
        ));
    }
    if res.format == SourceFormat::F06 && !res.has_table {
        let first = res.shapes.values().map(|s| s.line).min().unwrap_or(1);
        return Err(Error::input(
            at(first),
            "the file has eigenvectors but no REAL EIGENVALUES table: it is cut, or not a normal-modes run",
        ));
    }
    if res.format == SourceFormat::F06 && !res.end_of_job {
        warnings.push("the F06 has no END OF JOB line: the run may not have finished".into());
    }
    Ok(())
}

/// The F06 that supplies a punch file's generalized masses.
struct Companion<'a> {
    /// The F06.
    path: &'a Path,
    /// The subcase to read from it.
    subcase: Option<u32>,
    /// Eigenvalues at most this (rad²/s²) are rigid-body modes.
    rigid_lambda: f64,
}

/// Generalized masses (and the other table columns) for a punch file's `rows`, from the F06
/// of the same run: every mode must be in both, with the same eigenvalue.
fn take_companion_masses(
    rows: &mut [EigenRow],
    res: &ModalResults,
    at: &dyn Fn(usize) -> String,
    ctx: &Companion,
) -> Result<()> {
    let companion = ctx.path;
    if res.format != SourceFormat::Punch {
        return Err(Error::input(
            companion.display().to_string(),
            "generalized masses from a second file are for punch input only: the F06 has its own table",
        ));
    }
    let c = read_results(companion)?;
    if c.format != SourceFormat::F06 || !c.has_table {
        return Err(Error::input(
            companion.display().to_string(),
            "has no REAL EIGENVALUES table to take generalized masses from (an F06 of the same run is needed)",
        ));
    }
    let csub = choose_subcase(&c, companion, ctx.subcase)?;
    let crow = table_rows(&c, companion, csub)?;
    for row in rows.iter_mut() {
        let Some(t) = crow.iter().find(|t| t.mode == row.mode) else {
            return Err(Error::input(
                at(row.line),
                format!(
                    "mode {} is not in the REAL EIGENVALUES table of {}",
                    row.mode,
                    companion.display()
                ),
            ));
        };
        if !same_eigenvalue(row.eigenvalue, t.eigenvalue, ctx.rigid_lambda) {
            return Err(Error::input(
                at(row.line),
                format!(
                    "mode {}: eigenvalue {:e} here but {:e} in {}:{}: not the same run",
                    row.mode,
                    row.eigenvalue,
                    t.eigenvalue,
                    companion.display(),
                    t.line
                ),
            ));
        }
        row.radians = t.radians;
        row.generalized_mass = t.generalized_mass;
        row.generalized_stiffness = t.generalized_stiffness;
    }
    if let Some(t) = crow.iter().find(|t| !rows.iter().any(|r| r.mode == t.mode)) {
        return Err(Error::input(
            at(res.lines),
            format!(
                "mode {} of {}:{} has no eigenvector in this punch file",
                t.mode,
                companion.display(),
                t.line
            ),
        ));
    }
    Ok(())
}

/// Every mode of the table has its eigenvector, headed by the same eigenvalue, with the same
/// points, and only those; returns the points.
fn check_shapes(
    rows: &[EigenRow],
    shapes: &BTreeMap<u32, &ModeShape>,
    at: &dyn Fn(usize) -> String,
    rigid_lambda: f64,
) -> Result<BTreeSet<u64>> {
    for row in rows {
        let Some(s) = shapes.get(&row.mode) else {
            return Err(Error::input(
                at(row.line),
                format!(
                    "mode {} is in the eigenvalue table but has no REAL EIGENVECTOR block \
                     (the file may be truncated, or the eigenvector output restricted to some modes)",
                    row.mode
                ),
            ));
        };
        if let Some((ev, line)) = s.eigenvalue {
            if !same_eigenvalue(ev, row.eigenvalue, rigid_lambda) {
                return Err(Error::input(
                    at(line),
                    format!(
                        "the eigenvector of mode {} is headed by eigenvalue {ev:e}, the table (line {}) says {:e}",
                        row.mode, row.line, row.eigenvalue
                    ),
                ));
            }
        }
    }
    if let Some(s) = shapes
        .values()
        .find(|s| !rows.iter().any(|r| r.mode == s.mode))
    {
        return Err(Error::input(
            at(s.line),
            format!(
                "eigenvector of mode {} has no row in the eigenvalue table",
                s.mode
            ),
        ));
    }
    let all_points: BTreeSet<u64> = shapes
        .values()
        .flat_map(|s| s.points.keys().copied())
        .collect();
    for row in rows {
        let s = shapes[&row.mode];
        if s.points.len() != all_points.len() {
            let missing: Vec<u64> = all_points
                .iter()
                .filter(|p| !s.points.contains_key(p))
                .copied()
                .collect();
            return Err(Error::input(
                at(s.line),
                format!(
                    "the eigenvector of mode {} lacks point(s) {} that other modes print: \
                     it is incomplete (a truncated file?)",
                    row.mode,
                    ranges(missing)
                ),
            ));
        }
    }
    Ok(all_points)
}

/// The modes' frequencies and what the table says about them.
struct Frequencies {
    /// rad/s per mode, 0 for the rigid-body modes.
    omega: Vec<f64>,
    /// Mode numbers of the rigid-body modes.
    rigid: Vec<u32>,
    /// Modes that fail `eigenvalue = K_gen / M_gen`.
    mismatches: Vec<StiffnessMismatch>,
    /// Whether the table had generalized stiffnesses to check.
    stiffness_checked: bool,
}

/// Frequencies from the eigenvalues: eigenvalues within the rigid-body tolerance become
/// `omega = 0` exactly, a negative one beyond it is an error; the RADIANS column and
/// `K_gen / M_gen` are checked against the eigenvalue, and flexible modes close to the
/// tolerance are warned about.
fn frequencies(
    rows: &[EigenRow],
    options: &ImportOptions,
    rigid_lambda: f64,
    at: &dyn Fn(usize) -> String,
    warnings: &mut Vec<String>,
) -> Result<Frequencies> {
    let mut omega = Vec::with_capacity(rows.len());
    let mut rigid = Vec::new();
    let mut near = Vec::new();
    let mut mismatches = Vec::new();
    let mut stiffness_checked = false;
    for row in rows {
        let lam = row.eigenvalue;
        let is_rigid = lam.abs() <= rigid_lambda;
        if is_rigid {
            rigid.push(row.mode);
            omega.push(0.0);
        } else if lam < 0.0 {
            return Err(Error::input(
                at(row.line),
                format!(
                    "mode {} has a negative eigenvalue {lam:e} (|f| = {:.6} Hz) beyond the rigid-body tolerance \
                     {} Hz: the model has a mechanism or an unstable (buckled) configuration; raise the tolerance \
                     if this is a rigid-body mode",
                    row.mode,
                    (-lam).sqrt() / TWO_PI,
                    options.rigid_tolerance_hz
                ),
            ));
        } else {
            let w = lam.sqrt();
            if w / TWO_PI < 10.0 * options.rigid_tolerance_hz {
                near.push(row.mode);
            }
            if let Some(rad) = row.radians {
                if (rad - w).abs() > 1e-5 * w {
                    warnings.push(format!(
                        "mode {} (line {}): RADIANS column {rad:e} differs from sqrt(EIGENVALUE) = {w:e}; \
                         the eigenvalue is used",
                        row.mode, row.line
                    ));
                }
            }
            omega.push(w);
        }
        if let (Some(m), Some(k)) = (row.generalized_mass, row.generalized_stiffness) {
            stiffness_checked = true;
            let kom = k / m;
            let bad = if is_rigid {
                kom.abs() > rigid_lambda
            } else {
                (lam - kom).abs() > options.stiffness_rtol * lam.abs().max(kom.abs())
            };
            if bad || !kom.is_finite() {
                mismatches.push(StiffnessMismatch {
                    mode: row.mode,
                    eigenvalue: lam,
                    generalized_stiffness: k,
                    generalized_mass: m,
                    line: row.line,
                });
            }
        }
    }
    if !near.is_empty() {
        let list: Vec<String> = near.iter().map(|m| m.to_string()).collect();
        warnings.push(format!(
            "mode(s) {} are flexible but below {} Hz (10 x the rigid-body tolerance): check whether they are rigid-body modes",
            list.join(", "),
            10.0 * options.rigid_tolerance_hz
        ));
    }

    Ok(Frequencies {
        omega,
        rigid,
        mismatches,
        stiffness_checked,
    })
}

/// Mass normalisation: `1 / sqrt(M_gen)` per mode (1 where the file has no generalized
/// masses, with a warning) and what it amounts to.
fn normalise(
    rows: &[EigenRow],
    at: &dyn Fn(usize) -> String,
    warnings: &mut Vec<String>,
) -> Result<(Vec<f64>, Normalisation)> {
    let mut inv_sqrt_mass = Vec::with_capacity(rows.len());
    let mut masses = Vec::new();
    for row in rows {
        match row.generalized_mass {
            Some(m) if m.is_finite() && m > 0.0 => {
                masses.push(m);
                inv_sqrt_mass.push(1.0 / m.sqrt());
            }
            Some(m) => {
                return Err(Error::input(
                    at(row.line),
                    format!(
                        "mode {}: generalized mass {m:e} is not positive: cannot mass-normalise",
                        row.mode
                    ),
                ))
            }
            None => inv_sqrt_mass.push(1.0),
        }
    }
    let normalisation = if masses.len() < rows.len() {
        warnings.push(
            "a punch file has no generalized masses: the shapes are taken as mass-normalised (NASTRAN's default \
             NORM=MASS); if the run used NORM=MAX, give the F06 of the same run for the generalized masses"
                .into(),
        );
        Normalisation::Assumed
    } else {
        let off = masses.iter().filter(|m| (*m - 1.0).abs() > 1e-6).count();
        if off == 0 {
            Normalisation::AlreadyUnit
        } else {
            Normalisation::Divided {
                min_mass: masses.iter().copied().fold(f64::INFINITY, f64::min),
                max_mass: masses.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                modes: off,
            }
        }
    };

    Ok((inv_sqrt_mass, normalisation))
}

/// The modes of an import, for the DOF binding.
struct Modes<'a> {
    /// The eigenvalue table's rows, one per mode.
    rows: &'a [EigenRow],
    /// Each mode's eigenvector.
    shapes: &'a BTreeMap<u32, &'a ModeShape>,
    /// `1 / sqrt(M_gen)` per mode.
    inv_sqrt_mass: &'a [f64],
    /// The points every eigenvector prints.
    all_points: &'a BTreeSet<u64>,
}

/// The DOFs of a `DOFS.toml`, bound to the modes.
struct Bound {
    /// Input DOFs.
    inputs: Vec<Dof>,
    /// Output DOFs.
    outputs: Vec<Dof>,
    /// The inputs' mass-normalised shapes (SI), one row per input.
    rows_in: Vec<Vec<f64>>,
    /// The outputs' shapes, one row per output.
    rows_out: Vec<Vec<f64>>,
    /// One line per DOF for the report.
    lines: Vec<String>,
    /// Coordinate-system warnings of the bound grids.
    coord: Vec<String>,
}

/// Binds every DOF of `bindings` to its point of the eigenvectors: its SI shape values
/// (mass-normalised), unit and description.
fn bind_dofs(
    bindings: &DofsFile,
    res: &ModalResults,
    modes: &Modes,
    reference: &ModeShape,
    results: &Path,
) -> Result<Bound> {
    let dofs_at = |line: usize| format!("{}:{line}", bindings.path.display());
    let scales = UnitScales::of(bindings);
    let mut inputs = Vec::new();
    let mut outputs = Vec::new();
    let mut rows_in: Vec<Vec<f64>> = Vec::new();
    let mut rows_out: Vec<Vec<f64>> = Vec::new();
    let mut lines = Vec::new();
    let mut coord = Vec::new();
    for d in &bindings.dofs {
        let Some(p) = reference.points.get(&d.grid) else {
            return Err(Error::input(
                dofs_at(d.grid_line),
                format!(
                    "grid {} (DOF `{}`) is not among the points printed in {}: {}",
                    d.grid,
                    d.name,
                    results.display(),
                    ranges(modes.all_points.iter().copied())
                ),
            ));
        };
        let (unit, scale, what) = dof_unit(d, p.kind, &scales, &dofs_at)?;
        let c = if p.kind == PointKind::Grid {
            d.component as usize - 1
        } else {
            0
        };
        let values: Vec<f64> = modes
            .rows
            .iter()
            .zip(modes.inv_sqrt_mass)
            .map(|(row, s)| modes.shapes[&row.mode].points[&d.grid].values[c] * s * scale)
            .collect();
        if p.kind == PointKind::Grid {
            coord.extend(coordinate_warning(res, d, &what));
        }
        let description = if d.description.is_empty() {
            format!("NASTRAN {what}")
        } else {
            format!("{} (NASTRAN {what})", d.description)
        };
        let kind = if d.kind == DofKind::Input {
            "input"
        } else {
            "output"
        };
        lines.push(format!("{} <- {what} ({kind}, {unit})", d.name));
        let dof = Dof {
            name: d.name.clone(),
            unit,
            description,
        };
        match d.kind {
            DofKind::Input => {
                inputs.push(dof);
                rows_in.push(values);
            }
            DofKind::Output => {
                outputs.push(dof);
                rows_out.push(values);
            }
        }
    }
    Ok(Bound {
        inputs,
        outputs,
        rows_in,
        rows_out,
        lines,
        coord,
    })
}

/// SI per model unit of a mass-normalised shape value: of a translation, a rotation and a
/// scalar point.
struct UnitScales {
    /// Translations: length / sqrt(mass).
    trans: f64,
    /// Rotations: 1 / (sqrt(mass) length).
    rot: f64,
    /// Scalar points: 1 / sqrt(mass).
    scalar: f64,
}

impl UnitScales {
    fn of(bindings: &DofsFile) -> Self {
        Self {
            trans: bindings.length_m / bindings.mass_kg.sqrt(),
            rot: 1.0 / (bindings.mass_kg.sqrt() * bindings.length_m),
            scalar: 1.0 / bindings.mass_kg.sqrt(),
        }
    }
}

/// The SI unit, the scale from model units and a description of DOF `d` at a point of
/// `kind`; errors name the `DOFS.toml` line (`dofs_at`).
fn dof_unit(
    d: &DofBinding,
    kind: PointKind,
    scales: &UnitScales,
    dofs_at: &dyn Fn(usize) -> String,
) -> Result<(String, f64, String)> {
    let (trans, rot, scalar) = (scales.trans, scales.rot, scales.scalar);
    Ok(match kind {
        PointKind::Grid => {
            if d.component == 0 {
                return Err(Error::input(
                    dofs_at(d.component_line),
                    format!(
                        "DOF `{}`: {} is a grid point: component must be 1-6 (T1..R3)",
                        d.name, d.grid
                    ),
                ));
            }
            let rotation = d.component >= 4;
            let unit = match (d.kind, rotation) {
                (DofKind::Input, false) => "N",
                (DofKind::Input, true) => "N*m",
                (DofKind::Output, false) => "m",
                (DofKind::Output, true) => "rad",
            };
            if let Some(u) = &d.unit {
                if u != unit {
                    return Err(Error::input(
                            dofs_at(d.line),
                            format!(
                                "DOF `{}`: unit `{u}` does not fit component {} of a grid point as an {}: it is `{unit}`",
                                d.name,
                                component_name(d.component),
                                if d.kind == DofKind::Input { "input" } else { "output" }
                            ),
                        ));
                }
            }
            let what = format!("grid {} {}", d.grid, component_name(d.component));
            (unit.to_string(), if rotation { rot } else { trans }, what)
        }
        PointKind::Scalar => {
            if d.component > 1 {
                return Err(Error::input(
                    dofs_at(d.component_line),
                    format!(
                        "DOF `{}`: {} is a scalar point: component must be 0 or 1",
                        d.name, d.grid
                    ),
                ));
            }
            let Some(u) = &d.unit else {
                return Err(Error::input(
                    dofs_at(d.line),
                    format!(
                        "DOF `{}`: {} is a scalar point: give its SI `unit`",
                        d.name, d.grid
                    ),
                ));
            };
            (u.clone(), scalar, format!("scalar point {}", d.grid))
        }
    })
}

/// The model's name: the option, else the `DOFS.toml`'s, else the job title, else the
/// results file's stem.
fn model_name(
    options: &ImportOptions,
    bindings: &DofsFile,
    res: &ModalResults,
    results: &Path,
) -> String {
    options
        .name
        .clone()
        .or_else(|| bindings.name.clone())
        .or_else(|| res.title.clone().filter(|t| !t.trim().is_empty()))
        .unwrap_or_else(|| {
            results
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "imported".into())
        })
}

/// Lowest and highest flexible frequency, Hz, if there is a flexible mode.
fn flexible_range_hz(omega: &[f64]) -> Option<(f64, f64)> {
    let flexible: Vec<f64> = omega
        .iter()
        .filter(|w| **w > 0.0)
        .map(|w| w / TWO_PI)
        .collect();
    (!flexible.is_empty()).then(|| {
        (
            flexible.iter().copied().fold(f64::INFINITY, f64::min),
            flexible.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    })
}

/// Imports as [`import`] does and writes the model to `out` (a new or empty
/// directory). Nothing is written unless the import succeeds, and the directory
/// appears complete or not at all.
pub fn import_to_dir(
    results: &Path,
    dofs: &Path,
    damping: &DampingSpec,
    options: &ImportOptions,
    out: &Path,
) -> Result<Imported> {
    crate::io::atomic::require_new_or_empty_dir(
        out,
        &out.display().to_string(),
        "already exists and is not empty; choose a new output directory",
    )?;
    let imported = import(results, dofs, damping, options)?;
    save_model(&imported.model, &imported.metadata, out)?;
    Ok(imported)
}

/// A warning when a bound grid's components are not along the basic system's axes.
fn coordinate_warning(res: &ModalResults, d: &DofBinding, what: &str) -> Option<String> {
    match (res.format, &res.echo) {
        (SourceFormat::Punch, _) => Some(format!(
            "DOF `{}` ({what}): a punch file does not say which output coordinate system (GRID CD) the grid uses; \
             check that it is the basic system",
            d.name
        )),
        (SourceFormat::F06, None) => Some(format!(
            "DOF `{}` ({what}): the F06 has no sorted bulk data echo (ECHO = SORT), so the grid's output \
             coordinate system (CD) could not be checked",
            d.name
        )),
        (SourceFormat::F06, Some(echo)) => {
            if echo.ougcord.as_deref() == Some("BASIC") {
                return None;
            }
            match echo.grid_cd.get(&d.grid) {
                Some((0, _)) => None,
                Some((cd, line)) => Some(format!(
                    "DOF `{}` ({what}): the grid's components are printed in its local output coordinate system \
                     CD = {cd} (GRID at line {line}), not in the basic system",
                    d.name
                )),
                None => Some(format!(
                    "DOF `{}` ({what}): point {} has no GRID entry in the bulk data echo{}: its components may be \
                     in another coordinate system",
                    d.name,
                    d.grid,
                    match echo.aero_acsid {
                        Some(a) => format!(
                            " (an aerodynamic point? those are printed in the aerodynamic system ACSID = {a})"
                        ),
                        None => String::new(),
                    }
                )),
            }
        }
    }
}

/// Notes about the output coordinate systems of all printed grids.
fn file_coordinate_notes(res: &ModalResults, reference: &ModeShape) -> Vec<String> {
    let Some(echo) = &res.echo else {
        return Vec::new();
    };
    if echo.ougcord.as_deref() == Some("BASIC") {
        return vec!["PARAM,OUGCORD,BASIC: every output is in the basic coordinate system".into()];
    }
    let grids: Vec<u64> = reference
        .points
        .iter()
        .filter(|(_, p)| p.kind == PointKind::Grid)
        .map(|(id, _)| *id)
        .collect();
    let mut notes = Vec::new();
    let local: Vec<u64> = grids
        .iter()
        .copied()
        .filter(|g| echo.grid_cd.get(g).is_some_and(|(cd, _)| *cd != 0))
        .collect();
    if !local.is_empty() {
        notes.push(format!(
            "{} printed grid(s) use a local output coordinate system (CD != 0): {}",
            local.len(),
            ranges(local)
        ));
    }
    let unlisted: Vec<u64> = grids
        .iter()
        .copied()
        .filter(|g| !echo.grid_cd.contains_key(g))
        .collect();
    if !unlisted.is_empty() {
        notes.push(format!(
            "{} printed point(s) have no GRID entry in the bulk data echo{}: {}",
            unlisted.len(),
            match echo.aero_acsid {
                Some(a) => format!(" (aerodynamic points, printed in the aerodynamic system ACSID = {a}?)"),
                None => String::new(),
            },
            ranges(unlisted)
        ));
    }
    notes
}

/// The `[metadata]` table of an imported model.
fn provenance(
    report: &ImportReport,
    bindings: &DofsFile,
    dofs: &Path,
    mass_source: Option<&Path>,
    modes: &[u32],
) -> BTreeMap<String, toml::Value> {
    use toml::Value;
    let mut m = BTreeMap::new();
    let s = |v: &str| Value::String(v.to_string());
    m.insert(
        "importer".into(),
        s(&format!(
            "mmcsim {} model import-nastran",
            env!("CARGO_PKG_VERSION")
        )),
    );
    m.insert("source".into(), s(&report.source.display().to_string()));
    m.insert(
        "source_format".into(),
        s(match report.format {
            SourceFormat::F06 => "nastran-f06",
            SourceFormat::Punch => "nastran-punch",
        }),
    );
    if let Some(v) = &report.solver {
        m.insert("solver".into(), s(v));
    }
    if let Some(v) = &report.title {
        m.insert("title".into(), s(v));
    }
    if let Some(v) = report.subcase {
        m.insert("subcase".into(), Value::Integer(v.into()));
    }
    m.insert("dofs_file".into(), s(&dofs.display().to_string()));
    if let Some(p) = mass_source {
        m.insert("generalized_mass_from".into(), s(&p.display().to_string()));
    }
    m.insert(
        "nastran_modes".into(),
        Value::Array(modes.iter().map(|&k| Value::Integer(k.into())).collect()),
    );
    m.insert(
        "rigid_tolerance_hz".into(),
        Value::Float(report.rigid_tolerance_hz),
    );
    m.insert(
        "rigid_modes".into(),
        Value::Integer(report.rigid_modes.len() as i64),
    );
    m.insert(
        "normalisation".into(),
        s(match report.normalisation {
            Normalisation::AlreadyUnit => "generalized masses were 1",
            Normalisation::Divided { .. } => "divided by sqrt(generalized mass)",
            Normalisation::Assumed => {
                "assumed mass-normalised (no generalized masses in a punch file)"
            }
        }),
    );
    m.insert(
        "stiffness_mismatches".into(),
        Value::Integer(report.stiffness_mismatches.len() as i64),
    );
    m.insert("damping".into(), s(&report.damping));
    m.insert("units_length_m".into(), Value::Float(bindings.length_m));
    m.insert("units_mass_kg".into(), Value::Float(bindings.mass_kg));
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(mode: u32, eigenvalue: f64, subcase: Option<u32>, line: usize) -> EigenRow {
        EigenRow {
            mode,
            eigenvalue,
            radians: None,
            generalized_mass: Some(1.0),
            generalized_stiffness: None,
            line,
            subcase,
        }
    }

    #[test]
    fn several_subcases_need_a_choice() {
        let mut r = ModalResults::new(SourceFormat::F06);
        r.table = vec![row(1, 4.0, Some(1), 10), row(1, 9.0, Some(2), 20)];
        let p = Path::new("t.f06");
        let e = choose_subcase(&r, p, None).unwrap_err().to_string();
        assert!(e.contains("several subcases (1, 2)"), "{e}");
        assert_eq!(choose_subcase(&r, p, Some(2)).unwrap(), Some(2));
        assert!(choose_subcase(&r, p, Some(3))
            .unwrap_err()
            .to_string()
            .contains("no subcase 3"));
        let rows = table_rows(&r, p, Some(2)).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].eigenvalue, 9.0);
        // Without subcase labels, a mode printed twice with other values is refused.
        r.table = vec![row(1, 4.0, None, 10), row(1, 9.0, None, 20)];
        let e = table_rows(&r, p, None).unwrap_err().to_string();
        assert!(e.starts_with("t.f06:20: mode 1 appears again"), "{e}");
    }

    #[test]
    fn detects_the_format_from_the_content() {
        assert_eq!(detect_format("$TITLE   = X\n"), Some(SourceFormat::Punch));
        assert_eq!(
            detect_format("1  MSC.NASTRAN  PAGE 1\n"),
            Some(SourceFormat::F06)
        );
        assert_eq!(detect_format("hello\n"), None);
        assert_eq!(detect_format("\n\n"), None);
    }
}
