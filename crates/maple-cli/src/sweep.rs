//! `maple sweep plan|run|submit|status|exec S.toml`: grids of `maple train` runs from a sweep
//! file, their state read from the run directories ([`maple_lab::sweep`]: the file, the plan,
//! the cells), trained by a local job pool ([`local`]) or a Slurm job array ([`slurm`]),
//! summarised as the appendix does ([`report`]).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use maple_train::offline::TrainOptions;
use maple_train::store::EnsembleStore;

pub mod local;
pub mod report;
pub mod slurm;

use maple_lab::sweep::SweepFile;
use maple_lab::sweep::plan::{self, State, failure_note};

/// Arguments of `maple sweep`.
#[derive(clap::Args, Clone, Debug)]
pub struct SweepArgs {
    #[command(subcommand)]
    cmd: SweepCmd,
}

#[derive(clap::Subcommand, Clone, Debug)]
enum SweepCmd {
    /// List every run of the sweep with its state and the estimated cost of the rest.
    Plan {
        /// The sweep file.
        file: PathBuf,
        /// Jobs the cost estimate divides by.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Run directories (or folders of them) whose measured epoch times stand in for the
        /// algorithms this sweep has not measured yet. Repeatable.
        #[arg(long)]
        rates_from: Vec<PathBuf>,
    },
    /// Train the unfinished runs here, `--jobs` at a time (resumes partial runs, skips finished
    /// ones, goes on past failures).
    Run {
        /// The sweep file.
        file: PathBuf,
        /// Runs trained at once.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Engine threads of each run (default: the cores divided by --jobs).
        #[arg(long)]
        threads_per_job: Option<usize>,
    },
    /// The sweep's runs as the appendix reports them: Table 3 (a row per task and setting, mean
    /// ± s.e. over seeds), Fig. 8's grouped bars per setting axis, Table 3's grid as a heatmap,
    /// the best against the loosest setting (Figs 9–10), the learning curves per setting.
    Report(report::ReportArgs),
    /// Submit the unfinished runs to Slurm as one job array.
    Submit(slurm::SubmitArgs),
    /// The runs' states joined with the Slurm queue's.
    Status {
        /// The sweep file.
        file: PathBuf,
    },
    /// Train one run of the sweep by its run id (what `sweep run`'s jobs and the Slurm array
    /// tasks call); a failure is noted for `sweep plan` / `status`.
    Exec {
        /// The sweep file.
        file: PathBuf,
        /// The run id (a directory name that `sweep plan` lists).
        #[arg(long)]
        run: String,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
}

/// Runs `maple sweep`.
pub fn run(a: &SweepArgs, threads: usize) -> Result<()> {
    match &a.cmd {
        SweepCmd::Plan { file, jobs, rates_from } => {
            let mut p = plan::plan(&SweepFile::read(file)?)?;
            p.borrow_rates(rates_from)?;
            print!("{}", p.listing(*jobs));
            Ok(())
        }
        SweepCmd::Run { file, jobs, threads_per_job } => {
            let p = plan::plan(&SweepFile::read(file)?)?;
            let t = threads_per_job.unwrap_or_else(|| (threads / (*jobs).max(1)).max(1));
            local::run(&p, *jobs, t)
        }
        SweepCmd::Report(r) => report::run(r),
        SweepCmd::Submit(s) => slurm::submit(s),
        SweepCmd::Status { file } => slurm::status(file),
        SweepCmd::Exec { file, run, quiet } => exec(file, run, *quiet),
    }
}

/// `maple sweep exec`: trains run `id` of the sweep in this process, noting a failure in
/// `<dir>/.sweep/failed/<id>.txt` (removed once it trains without error).
fn exec(file: &std::path::Path, id: &str, quiet: bool) -> Result<()> {
    let sweep = SweepFile::read(file)?;
    let p = plan::plan(&sweep)?;
    let Some(r) = p.runs.iter().find(|r| r.id == id) else {
        bail!("{} has no run {id} (`maple sweep plan` lists them)", file.display());
    };
    if r.state == State::Finished {
        println!("{id} is finished; nothing to train");
        return Ok(());
    }
    // One ensemble per (data, fit settings) for the whole sweep.
    let opts = TrainOptions {
        until_epoch: None,
        ensemble_store: Some(EnsembleStore::new(plan::state_dir(&sweep.dir).join("ensembles"))),
    };
    let note = failure_note(&sweep.dir, id);
    let p = crate::cmd_train::Plan::new(r.request.clone(), r.dir.clone());
    let result = crate::cmd_train::execute(&p, quiet, &opts).map(|()| {
        crate::cmd_train::exit_if_signalled(&r.dir);
    });
    match result {
        Ok(()) => {
            let _ = std::fs::remove_file(&note);
            Ok(())
        }
        Err(e) => {
            let text = format!("{e:#}\n");
            if let Some(parent) = note.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("creating {}", parent.display()))?;
            }
            maple_core::atomic_write(&note, text.as_bytes())
                .with_context(|| format!("writing {}", note.display()))?;
            Err(e)
        }
    }
}
