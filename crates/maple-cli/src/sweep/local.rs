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
    announce(plan, todo.len(), jobs, threads);
    signals::install();
    let t0 = Instant::now();
    let mut pool = JobPool {
        sweep_file: &sweep_file,
        dir,
        jobs,
        threads,
        todo: &todo,
        next: 0,
        running: Vec::new(),
        results: Vec::new(),
        durations: Vec::new(),
    };
    let mut forwarded = false;
    loop {
        pool.launch()?;
        if pool.running.is_empty() {
            break;
        }
        if let Some(sig) = signals::requested()
            && !forwarded
        {
            forwarded = true;
            pool.forward_stop(sig);
        }
        std::thread::sleep(Duration::from_millis(100));
        pool.reap()?;
    }
    summarise(dir, todo.len(), &pool.results, t0)
}

/// The opening lines: how many runs are finished, to train and how; the runs skipped as
/// diverged or held by another process.
fn announce(plan: &SweepPlan, to_train: usize, jobs: usize, threads: usize) {
    let dir = &plan.file.dir;
    let finished = plan.runs.iter().filter(|r| r.state == State::Finished).count();
    eprintln!(
        "sweep {}: {} run(s): {finished} finished already, {to_train} to train, {jobs} at a time with {threads} \
         thread(s) each; logs in {}",
        dir.display(),
        plan.runs.len(),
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
}

/// The jobs of a local sweep: the runs to train, those running (child, run, start), and how
/// the finished ones ended.
struct JobPool<'a> {
    sweep_file: &'a Path,
    dir: &'a Path,
    /// Jobs at a time.
    jobs: usize,
    /// Threads per job.
    threads: usize,
    todo: &'a [&'a PlannedRun],
    /// The next run of `todo` to start.
    next: usize,
    running: Vec<(Child, &'a PlannedRun, Instant)>,
    results: Vec<(&'a PlannedRun, Ended)>,
    /// Wall seconds of the runs trained to the end (for the ETA).
    durations: Vec<f64>,
}

impl JobPool<'_> {
    /// Starts runs until every slot is busy, none is left or a stop was asked for.
    fn launch(&mut self) -> Result<()> {
        while self.running.len() < self.jobs
            && self.next < self.todo.len()
            && signals::requested().is_none()
        {
            let r = self.todo[self.next];
            self.next += 1;
            let child = spawn(self.sweep_file, r, self.dir, self.threads)?;
            eprintln!("  started {} ({})", r.id, r.point.label());
            self.running.push((child, r, Instant::now()));
        }
        Ok(())
    }

    /// Passes the stop signal `sig` on to the running jobs (SIGTERM: stop after the epoch).
    fn forward_stop(&self, sig: i32) {
        eprintln!(
            "{}: no new runs; asking the {} running job(s) to stop after their epoch",
            signals::name(sig),
            self.running.len()
        );
        for (c, _, _) in &self.running {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
        }
    }

    /// Collects the jobs that ended, reporting each with the progress and the ETA.
    fn reap(&mut self) -> Result<()> {
        let running = std::mem::take(&mut self.running);
        let mut still = Vec::with_capacity(running.len());
        for (mut child, r, started) in running {
            match child.try_wait().context("waiting for a job")? {
                None => still.push((child, r, started)),
                Some(status) => {
                    let e = ended(status, r, self.dir);
                    let secs = started.elapsed().as_secs_f64();
                    if e == Ended::Finished {
                        self.durations.push(secs);
                    }
                    self.results.push((r, e.clone()));
                    self.report_ended(r, &e, secs);
                }
            }
        }
        self.running = still;
        Ok(())
    }

    /// `[done/total] how: run in h:mm:ss; ETA …` (the ETA from the mean finished run).
    fn report_ended(&self, r: &PlannedRun, e: &Ended, secs: f64) {
        let done = self.results.len();
        let left = self.todo.len() - done;
        let eta = match self.durations.is_empty() {
            true => "unknown".to_string(),
            false => {
                let mean = self.durations.iter().sum::<f64>() / self.durations.len() as f64;
                hms(mean * left as f64 / self.jobs as f64)
            }
        };
        let what = match e {
            Ended::Finished => "finished".to_string(),
            Ended::Stopped => "stopped (checkpoint written)".to_string(),
            Ended::Failed(why) => format!("FAILED: {why}"),
        };
        eprintln!("[{done}/{}] {what}: {} in {}; ETA {eta}", self.todo.len(), r.id, hms(secs));
    }
}

/// The closing summary and the exit: the failures listed, 128 + the signal after a stop, an
/// error when a run failed.
fn summarise(
    dir: &Path,
    to_train: usize,
    results: &[(&PlannedRun, Ended)],
    t0: Instant,
) -> Result<()> {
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
        to_train - results.len(),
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
