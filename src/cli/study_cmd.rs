//! `mmcsim study STUDY.toml --out DIR` and `mmcsim merge DIR... --out DIR`.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::study::{merge, run_study, Plan, Requirement, RunOptions};

use super::run::BackendArgs;

/// Arguments of `mmcsim study`.
#[derive(Debug, clap::Args)]
pub struct StudyArgs {
    /// Study file (a base scenario + `[study]`, docs/studies.md).
    pub study: PathBuf,
    /// Output directory (new or empty, or an interrupted run's with --resume).
    #[arg(long)]
    pub out: PathBuf,
    /// Run the k-th of K deterministic, contiguous subsets of the cases (1-based), e.g. 3/10.
    #[arg(long)]
    pub shard: Option<String>,
    /// Continue an interrupted run in --out: finished chunks are kept, the rest computed.
    #[arg(long)]
    pub resume: bool,
    /// Largest number of cases per batch and chunk file (default: what fits the memory, at most 64).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Memory the batches may use, GiB (default: half the available memory).
    #[arg(long)]
    pub memory_gb: Option<f64>,
    /// Requirement on the compensated jitter, OUTPUT@WINDOW<LIMIT (arcsec), e.g.
    /// ceres_los_roll@1<0.1; leave OUTPUT out for every axis. Repeatable.
    #[arg(long = "require")]
    pub require: Vec<String>,
    /// Backend options.
    #[command(flatten)]
    pub backend: BackendArgs,
}

/// Arguments of `mmcsim merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Shard output directories of one study.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory (new or empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Requirement, as for `mmcsim study`. Repeatable.
    #[arg(long = "require")]
    pub require: Vec<String>,
}

/// `mmcsim study`.
pub fn study(a: &StudyArgs) -> Result<()> {
    // First: a signal from here on stops the run at its next check (src/cli/signals.rs).
    super::signals::install()?;
    let mut opts = RunOptions::from_args(
        &a.out,
        a.shard.as_deref(),
        a.resume,
        a.batch,
        a.memory_gb,
        &a.require,
    )?;
    let plan = Plan::load(&a.study)?;
    opts.check_requirements(&plan)?;
    let backends = a.backend.open_stages()?;
    opts.progress = super::progress::reporter();
    let shard = opts.shard;
    let range = shard.range(plan.n_cases);
    eprintln!(
        "study: {} ({} cases; shard {}/{}: cases {}..{}; definition sha256 {})",
        plan.name,
        plan.n_cases,
        shard.k,
        shard.of,
        range.start,
        range.end,
        &plan.hash[..16]
    );
    let r = run_study(&plan, backends.stages(), &opts).inspect_err(|e| {
        if matches!(e, Error::Interrupted { .. }) {
            eprintln!("{}", resume_hint(a));
        }
    })?;
    let summary = std::fs::read_to_string(a.out.join("summary.txt"))
        .map_err(|e| Error::io(&a.out.join("summary.txt"), e))?;
    print!("{summary}");
    eprintln!(
        "{} of {} cases computed in {:.3} s ({:.3} cases/s, batches of {}); wrote {}",
        r.computed,
        r.cases.end - r.cases.start,
        r.seconds,
        r.computed as f64 / r.seconds.max(1e-9),
        r.batch,
        a.out.display()
    );
    Ok(())
}

/// What an interrupted `mmcsim study` prints before its error line: what was kept and the
/// command that continues the run.
fn resume_hint(a: &StudyArgs) -> String {
    let mut cmd = format!(
        "mmcsim study {} --out {} --resume",
        a.study.display(),
        a.out.display()
    );
    if let Some(s) = &a.shard {
        cmd.push_str(&format!(" --shard {s}"));
    }
    format!(
        "study: stopped; the finished chunks are kept in {}. Continue with the same options: {cmd}",
        a.out.join("chunks").display()
    )
}

/// `mmcsim merge`.
pub fn merge_cmd(a: &MergeArgs) -> Result<()> {
    let reqs = Requirement::parse_all(&a.require)?;
    let m = merge(&a.dirs, &a.out, &reqs)?;
    eprintln!(
        "merged {} shard(s): {} cases of {}; wrote {}",
        a.dirs.len(),
        m.n_cases,
        m.name,
        a.out.display()
    );
    Ok(())
}
