//! The Slurm executor: `maple sweep submit S.toml --slurm` and `maple sweep status S.toml`.
//!
//! `submit` writes `<dir>/.sweep/slurm/array-<unix time>.sh`, a job array with one task per
//! run that wants training (throttled by `%K` with `--max-parallel K`), submits it with
//! `sbatch --parsable`, and appends the job id with its runs to `<dir>/.sweep/slurm/jobs.json`.
//! Each task `exec`s `maple sweep exec S.toml --run <id>`, so the batch shell *is* `maple` and
//! Slurm's signals reach it: `--signal=B:USR1@<lead>` (default 300 s before the time limit)
//! and `scancel`'s SIGTERM make the run write a checkpoint after its epoch and exit; submitting
//! the sweep again resumes it. `status` prints the runs' states (from their directories) beside
//! the queue's view of their tasks (`squeue -t all`, which keeps finished jobs for
//! `MinJobAge`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use maple_lab::sweep::SweepFile;
use maple_lab::sweep::plan::{self, PlannedRun, state_dir};

/// Arguments of `maple sweep submit`.
#[derive(clap::Args, Clone, Debug)]
pub struct SubmitArgs {
    /// The sweep file.
    pub file: PathBuf,
    /// Submit to Slurm (the only scheduler supported; required so the intent is explicit).
    #[arg(long, required = true)]
    pub slurm: bool,
    /// `--partition`.
    #[arg(long)]
    pub partition: Option<String>,
    /// `--time` of each task (e.g. `2-00:00:00`).
    #[arg(long)]
    pub time: Option<String>,
    /// `--cpus-per-task` (also each run's engine threads).
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// `--mem` of each task (e.g. `8G`).
    #[arg(long)]
    pub mem: Option<String>,
    /// At most this many tasks at once (`--array=…%K`).
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Seconds before the time limit at which Slurm sends SIGUSR1 (the run stops after its
    /// epoch with a checkpoint; make it longer than an epoch).
    #[arg(long, default_value_t = 300)]
    pub signal_lead: u64,
    /// Write the batch script and print it, submit nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// One submitted array (`jobs.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Submitted {
    /// Slurm's job id of the array.
    pub job: String,
    /// The batch script.
    pub script: PathBuf,
    /// Run id of each array task, by task index.
    pub runs: Vec<String>,
    /// Unix time of the submission.
    pub submitted: u64,
}

fn jobs_file(dir: &Path) -> PathBuf {
    state_dir(dir).join("slurm").join("jobs.json")
}

fn read_jobs(dir: &Path) -> Result<Vec<Submitted>> {
    let path = jobs_file(dir);
    match std::fs::read_to_string(&path) {
        Ok(t) => serde_json::from_str(&t).with_context(|| format!("reading {}", path.display())),
        Err(_) => Ok(Vec::new()),
    }
}

/// Single-quotes `s` for a POSIX shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The batch script of `runs` (see the module docs).
pub fn script(
    a: &SubmitArgs,
    sweep_file: &Path,
    dir: &Path,
    cwd: &Path,
    exe: &Path,
    runs: &[&PlannedRun],
) -> String {
    let name = sweep_file.file_stem().map_or("sweep".into(), |s| s.to_string_lossy().to_string());
    let logs = std::path::absolute(state_dir(dir).join("logs")).unwrap_or_else(|_| state_dir(dir));
    let mut s = String::from("#!/bin/bash\n");
    let mut opt = |k: &str, v: String| s.push_str(&format!("#SBATCH --{k}={v}\n"));
    opt("job-name", format!("maple-{name}"));
    let throttle = a.max_parallel.map(|k| format!("%{k}")).unwrap_or_default();
    opt("array", format!("0-{}{throttle}", runs.len() - 1));
    opt("cpus-per-task", a.cpus_per_task.to_string());
    opt("chdir", cwd.display().to_string());
    opt("output", format!("{}/slurm-%A_%a.out", logs.display()));
    opt("open-mode", "append".into());
    opt("signal", format!("B:USR1@{}", a.signal_lead));
    if let Some(p) = &a.partition {
        opt("partition", p.clone());
    }
    if let Some(t) = &a.time {
        opt("time", t.clone());
    }
    if let Some(m) = &a.mem {
        opt("mem", m.clone());
    }
    s.push_str("# Written by `maple sweep submit`: one task per run id, in task order.\n");
    s.push_str("runs=(\n");
    for r in runs {
        s.push_str(&format!("  {}  # {}\n", quote(&r.id), r.point.label().replace('\n', " ")));
    }
    s.push_str(")\n");
    s.push_str(&format!(
        "exec {} --threads {} sweep exec {} --run \"${{runs[$SLURM_ARRAY_TASK_ID]}}\" --quiet\n",
        quote(&exe.display().to_string()),
        a.cpus_per_task,
        quote(&sweep_file.display().to_string())
    ));
    s
}

/// `maple sweep submit`.
pub fn submit(a: &SubmitArgs) -> Result<()> {
    let sweep = SweepFile::read(&a.file)?;
    let p = plan::plan(&sweep)?;
    let todo: Vec<&PlannedRun> = p.runs.iter().filter(|r| r.state.wants_training()).collect();
    if todo.is_empty() {
        println!(
            "sweep {}: every run is finished, diverged or running; nothing to submit",
            sweep.dir.display()
        );
        return Ok(());
    }
    let sweep_file = std::fs::canonicalize(&a.file)?;
    let cwd = std::env::current_dir().context("the current directory")?;
    let exe = std::env::current_exe().context("finding the maple executable")?;
    let text = script(a, &sweep_file, &sweep.dir, &cwd, &exe, &todo);
    let slurm_dir = state_dir(&sweep.dir).join("slurm");
    std::fs::create_dir_all(&slurm_dir)
        .with_context(|| format!("creating {}", slurm_dir.display()))?;
    std::fs::create_dir_all(state_dir(&sweep.dir).join("logs"))?;
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let script_path = slurm_dir.join(format!("array-{now}.sh"));
    maple_core::atomic_write(&script_path, text.as_bytes())
        .with_context(|| format!("writing {}", script_path.display()))?;
    if a.dry_run {
        print!("{text}");
        println!("# (dry run: written to {}, not submitted)", script_path.display());
        return Ok(());
    }
    let job = sbatch(&script_path)?;
    let mut jobs = read_jobs(&sweep.dir)?;
    jobs.push(Submitted {
        job: job.clone(),
        script: script_path.clone(),
        runs: todo.iter().map(|r| r.id.clone()).collect(),
        submitted: now,
    });
    let json = serde_json::to_string_pretty(&jobs)?;
    maple_core::atomic_write(&jobs_file(&sweep.dir), json.as_bytes())?;
    println!(
        "submitted job array {job}: {} run(s) of {} ({}); `maple sweep status {}` follows it",
        todo.len(),
        sweep.dir.display(),
        script_path.display(),
        a.file.display()
    );
    Ok(())
}

/// Submits the batch script with `sbatch --parsable`; the array's job id.
fn sbatch(script_path: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(script_path)
        .output()
        .context("running sbatch (is Slurm installed and on PATH?)")?;
    if !out.status.success() {
        bail!(
            "sbatch {} failed ({}): {}",
            script_path.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let job = stdout.trim().split(';').next().unwrap_or("").to_string();
    if job.is_empty() || !job.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed {stdout:?}, not a job id");
    }
    Ok(job)
}

/// Queue states of the tasks of array `job`: task index → state (`squeue -h -t all`).
/// Pending ranges (`12_[3-5%2]`) are expanded.
pub fn queue_states(job: &str) -> Result<Vec<(usize, String)>> {
    let out = Command::new("squeue")
        .args(["-h", "-t", "all", "-j", job, "-o", "%i %T"])
        .output()
        .context("running squeue")?;
    // A job that left the queue (older than MinJobAge) is an error for squeue: no states.
    if !out.status.success() {
        return Ok(Vec::new());
    }
    Ok(parse_queue(&String::from_utf8_lossy(&out.stdout), job))
}

/// Parses `squeue -o "%i %T"` lines of array `job`.
pub fn parse_queue(text: &str, job: &str) -> Vec<(usize, String)> {
    let mut v = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let (Some(id), Some(state)) = (it.next(), it.next()) else { continue };
        let Some(task) = id.strip_prefix(job).and_then(|t| t.strip_prefix('_')) else { continue };
        if let Ok(i) = task.parse::<usize>() {
            v.push((i, state.to_string()));
            continue;
        }
        // `[3-5%2]`, `[3,5-6]`
        let inner = task.trim_start_matches('[').trim_end_matches(']');
        let inner = inner.split('%').next().unwrap_or("");
        for part in inner.split(',') {
            let (lo, hi) = part.split_once('-').unwrap_or((part, part));
            if let (Ok(lo), Ok(hi)) = (lo.parse::<usize>(), hi.parse::<usize>()) {
                v.extend((lo..=hi).map(|i| (i, state.to_string())));
            }
        }
    }
    v
}

/// `maple sweep status`.
pub fn status(file: &Path) -> Result<()> {
    let sweep = SweepFile::read(file)?;
    let p = plan::plan(&sweep)?;
    print!("{}", p.listing(1));
    let jobs = read_jobs(&sweep.dir)?;
    if jobs.is_empty() {
        println!("no Slurm submissions recorded for this sweep");
        return Ok(());
    }
    for j in &jobs {
        let states = queue_states(&j.job)?;
        println!("job array {} ({} task(s)):", j.job, j.runs.len());
        for (i, id) in j.runs.iter().enumerate() {
            let q = states
                .iter()
                .find(|(t, _)| *t == i)
                .map_or("not in the queue", |(_, s)| s.as_str());
            let run = p
                .runs
                .iter()
                .find(|r| &r.id == id)
                .map_or("not in the sweep any more".to_string(), |r| r.state.describe(r.epochs));
            println!("  task {i:>3}  queue {q:<12} run {run:<16} {id}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
