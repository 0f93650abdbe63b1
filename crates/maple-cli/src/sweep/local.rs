//! The local executor: `maple sweep run S.toml --jobs N --threads-per-job T`.
//!
//! Trains the runs that want training (new, partial, failed), N at a time, each in its own
//! process (`maple --threads T sweep exec S.toml --run ID`, so a crash or a divergence stays in
//! its run) with its output appended to `<dir>/.sweep/logs/<run id>.log`. Finished runs are
//! skipped, partial ones resume from their newest checkpoint, diverged ones are reported, runs
//! another process holds are left to it. A failed run does not stop the others; the failures are
//! listed at the end and the command exits non-zero. SIGINT / SIGTERM stop launching, pass the
//! stop to the running jobs (each writes a checkpoint after its epoch) and wait for them; the
//! same command later continues where they stopped.

use std::fs::OpenOptions;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use maple_train::run::Status;

use crate::signals;
use maple_lab::sweep::plan::{PlannedRun, State, SweepPlan, failure_note, hours, state_dir};

/// How one job ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Ended {
    /// All epochs done.
    Finished,
    /// Stopped by a signal with a checkpoint (resumed next time).
    Stopped,
    /// Failed; the reason's first line.
    Failed(String),
}

/// The log file of run `id`.
pub fn log_path(dir: &Path, id: &str) -> std::path::PathBuf {
    state_dir(dir).join("logs").join(format!("{id}.log"))
}

fn spawn(sweep_file: &Path, run: &PlannedRun, dir: &Path, threads: usize) -> Result<Child> {
    let log = log_path(dir, &run.id);
    std::fs::create_dir_all(log.parent().unwrap_or(dir))
        .with_context(|| format!("creating {}", log.display()))?;
    let out = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .with_context(|| format!("opening {}", log.display()))?;
    let err = out.try_clone().context("duplicating the log handle")?;
    let exe = std::env::current_exe().context("finding the maple executable")?;
    Command::new(exe)
        .arg("--threads")
        .arg(threads.to_string())
        .args(["sweep", "exec"])
        .arg(sweep_file)
        .args(["--run", &run.id, "--quiet"])
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting the job of {}", run.id))
}

/// How a finished job ended, from its exit status and its run's files.
fn ended(status: std::process::ExitStatus, run: &PlannedRun, dir: &Path) -> Ended {
    match status.code() {
        Some(0) => {
            if run_finished(&run.dir) {
                Ended::Finished
            } else {
                Ended::Stopped
            }
        }
        // Stopped by a signal: after a checkpoint (exit 128 + signal), or killed outright
        // (during the ensemble fit, whose per-epoch checkpoints keep its progress).
        Some(c) if c > 128 => Ended::Stopped,
        None if status.signal().is_some() => Ended::Stopped,
        _ => {
            let why = std::fs::read_to_string(failure_note(dir, &run.id))
                .ok()
                .and_then(|t| t.lines().next().map(str::to_string))
                .unwrap_or_else(|| format!("exit status {status}"));
            Ended::Failed(why)
        }
    }
}

fn run_finished(run_dir: &Path) -> bool {
    maple_train::run::read_meta(run_dir).is_some_and(|m| m.status == Status::Finished)
}

fn hms(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Runs the sweep's unfinished runs (see the module docs).
pub fn run(plan: &SweepPlan, jobs: usize, threads: usize) -> Result<()> {
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let dir = &plan.file.dir;
    let sweep_file = std::fs::canonicalize(&plan.file.path)
        .with_context(|| format!("finding {}", plan.file.path.display()))?;
    let todo: Vec<&PlannedRun> = plan.runs.iter().filter(|r| r.state.wants_training()).collect();
    let finished = plan.runs.iter().filter(|r| r.state == State::Finished).count();
    eprintln!(
        "sweep {}: {} run(s): {finished} finished already, {} to train, {jobs} at a time with {threads} \
         thread(s) each; logs in {}",
        dir.display(),
        plan.runs.len(),
        todo.len(),
        state_dir(dir).join("logs").display()
    );
    for r in &plan.runs {
        match &r.state {
            State::Diverged { epochs_done } => eprintln!(
                "  skipped (diverged at epoch {epochs_done}; rerunning would diverge again): {}",
                r.id
            ),
            State::Running { holder } => {
                eprintln!("  skipped (being trained by {holder}): {}", r.id)
            }
            _ => {}
        }
    }
    signals::install();
    let t0 = Instant::now();
    let mut next = 0;
    let mut running: Vec<(Child, &PlannedRun, Instant)> = Vec::new();
    let mut results: Vec<(&PlannedRun, Ended)> = Vec::new();
    let mut durations: Vec<f64> = Vec::new();
    let mut forwarded = false;
    loop {
        while running.len() < jobs && next < todo.len() && signals::requested().is_none() {
            let r = todo[next];
            next += 1;
            let child = spawn(&sweep_file, r, dir, threads)?;
            eprintln!("  started {} ({})", r.id, r.point.label());
            running.push((child, r, Instant::now()));
        }
        if running.is_empty() {
            break;
        }
        if let Some(sig) = signals::requested()
            && !forwarded
        {
            forwarded = true;
            eprintln!(
                "{}: no new runs; asking the {} running job(s) to stop after their epoch",
                signals::name(sig),
                running.len()
            );
            for (c, _, _) in &running {
                // SAFETY: sending a signal to our own child process.
                unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            }
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut still = Vec::with_capacity(running.len());
        for (mut child, r, started) in running {
            match child.try_wait().context("waiting for a job")? {
                None => still.push((child, r, started)),
                Some(status) => {
                    let e = ended(status, r, dir);
                    let secs = started.elapsed().as_secs_f64();
                    if e == Ended::Finished {
                        durations.push(secs);
                    }
                    results.push((r, e.clone()));
                    let done = results.len();
                    let left = todo.len() - done;
                    let eta = match durations.is_empty() {
                        true => "unknown".to_string(),
                        false => {
                            let mean = durations.iter().sum::<f64>() / durations.len() as f64;
                            hms(mean * left as f64 / jobs as f64)
                        }
                    };
                    let what = match &e {
                        Ended::Finished => "finished".to_string(),
                        Ended::Stopped => "stopped (checkpoint written)".to_string(),
                        Ended::Failed(why) => format!("FAILED: {why}"),
                    };
                    eprintln!(
                        "[{done}/{}] {what}: {} in {}; ETA {eta}",
                        todo.len(),
                        r.id,
                        hms(secs)
                    );
                }
            }
        }
        running = still;
    }
    let count = |f: fn(&Ended) -> bool| results.iter().filter(|(_, e)| f(e)).count();
    let n_fin = count(|e| *e == Ended::Finished);
    let n_stop = count(|e| *e == Ended::Stopped);
    let failed: Vec<_> = results
        .iter()
        .filter_map(|(r, e)| match e {
            Ended::Failed(why) => Some((r, why)),
            _ => None,
        })
        .collect();
    println!(
        "sweep {}: {n_fin} run(s) trained to the end, {n_stop} stopped, {} failed, {} not started \
         ({} of wall time)",
        dir.display(),
        failed.len(),
        todo.len() - results.len(),
        hours(t0.elapsed().as_secs_f64())
    );
    for (r, why) in &failed {
        println!("  failed: {} ({why}); log {}", r.id, log_path(dir, &r.id).display());
    }
    if let Some(sig) = signals::requested() {
        eprintln!("stopped by {}; the same command continues the sweep", signals::name(sig));
        std::process::exit(128 + sig);
    }
    if !failed.is_empty() {
        bail!(
            "{} run(s) of the sweep failed (listed above); `maple sweep run` retries them",
            failed.len()
        );
    }
    Ok(())
}
