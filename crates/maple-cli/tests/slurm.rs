//! `maple sweep submit --slurm` against a real Slurm (a single-node cluster that
//! `scripts/test.sh` starts with `scripts/slurm/start.sh` and then runs this file with
//! `MAPLE_SLURM=1`): a sweep's runs finish as a job array, a failing task is reported as failed,
//! and a run cancelled with `scancel` (SIGTERM: it checkpoints and exits) resumes when the sweep
//! is submitted again. Without `MAPLE_SLURM=1` the test says it is skipped and returns
//! (scripts/test.sh prints why Slurm could not be started).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{TINY, dataset, maple, ok, tmp};

/// The job id `maple sweep submit` printed.
fn job_id(out: &str) -> String {
    let rest = out.split("submitted job array ").nth(1).unwrap_or_else(|| panic!("{out}"));
    rest.split(':').next().unwrap().trim().to_string()
}

/// Waits until `job` has no task pending or running.
fn wait_done(job: &str) {
    let t0 = Instant::now();
    loop {
        let o = Command::new("squeue").args(["-h", "-j", job, "-o", "%T"]).output().unwrap();
        let live = String::from_utf8_lossy(&o.stdout)
            .lines()
            .any(|l| ["PENDING", "RUNNING", "CONFIGURING", "COMPLETING"].contains(&l.trim()));
        if !live {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "job {job} still queued after 10 min");
        std::thread::sleep(Duration::from_millis(300));
    }
}

fn metrics_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

fn run_dir(sweep_dir: &Path, prefix: &str) -> PathBuf {
    std::fs::read_dir(sweep_dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(prefix)))
        .unwrap_or_else(|| panic!("no {prefix}* in {}", sweep_dir.display()))
}

#[test]
fn slurm_runs_a_sweep_reports_a_failed_task_and_resumes_a_cancelled_run() {
    if std::env::var("MAPLE_SLURM").as_deref() != Ok("1") {
        eprintln!("SKIPPED: MAPLE_SLURM=1 is not set (scripts/test.sh sets it once Slurm is up)");
        return;
    }
    let dir = tmp("slurm", "array");
    let data = dataset(&dir);

    // Three runs as one array, two at a time: two train, one fails (its dataset is missing).
    let sweep = dir.join("grid.toml");
    let runs = dir.join("runs");
    std::fs::write(
        &sweep,
        format!(
            "dir = {runs:?}\n[base]\nenv = \"hopper\"\nepochs = 2\n{TINY}\n[[zip]]\nalgo = [\"maple\", \"sac-offline\", \
             \"mopo\"]\ndataset = [{data:?}, {data:?}, {:?}]\n",
            dir.join("missing.hdf5")
        ),
    )
    .unwrap();
    let out = ok(&maple()
        .args(["sweep", "submit", "--slurm", "--max-parallel", "2"])
        .arg(&sweep)
        .output()
        .unwrap());
    let job = job_id(&out);
    let script = std::fs::read_dir(runs.join(".sweep/slurm"))
        .unwrap()
        .flatten()
        .find(|e| e.path().extension().is_some_and(|x| x == "sh"));
    let script = std::fs::read_to_string(script.unwrap().path()).unwrap();
    assert!(script.contains("#SBATCH --array=0-2%2") && script.contains("B:USR1@300"), "{script}");
    wait_done(&job);
    let status = ok(&maple().args(["sweep", "status"]).arg(&sweep).output().unwrap());
    assert!(status.contains("2 finished") && status.contains("1 failed"), "{status}");
    assert_eq!(status.matches("queue COMPLETED").count(), 2, "{status}");
    assert_eq!(status.matches("queue FAILED").count(), 1, "{status}");
    assert!(status.contains("missing.hdf5"), "the failure's reason: {status}");

    // A long run, cancelled while it trains, then submitted again: it resumes to its end.
    let long = dir.join("long.toml");
    let long_runs = dir.join("long-runs");
    std::fs::write(
        &long,
        format!(
            "dir = {long_runs:?}\n[base]\nalgo = \"maple\"\ndataset = {data:?}\nepochs = 400\n\
             checkpoint_every = 1000\nenv = \"hopper\"\n{TINY}"
        ),
    )
    .unwrap();
    let job =
        job_id(&ok(&maple().args(["sweep", "submit", "--slurm"]).arg(&long).output().unwrap()));
    let t0 = Instant::now();
    let run = loop {
        if let Ok(e) = std::fs::read_dir(&long_runs) {
            let found = e.flatten().map(|e| e.path()).find(|p| metrics_rows(p) >= 3);
            if let Some(p) = found {
                break p;
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "the long run trained no epoch");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(Command::new("scancel").arg(&job).status().unwrap().success());
    wait_done(&job);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("meta.json")).unwrap()).unwrap();
    let done = meta["epochs_done"].as_u64().unwrap();
    assert_eq!(meta["status"], "stopped", "scancel's SIGTERM stops with a checkpoint: {meta}");
    assert!(done < 400 && run.join(format!("checkpoints/epoch-{done:04}")).is_dir());
    let status = ok(&maple().args(["sweep", "status"]).arg(&long).output().unwrap());
    assert!(
        status.contains(&format!("partial {done}/400")) && status.contains("CANCELLED"),
        "{status}"
    );
    let job =
        job_id(&ok(&maple().args(["sweep", "submit", "--slurm"]).arg(&long).output().unwrap()));
    wait_done(&job);
    assert_eq!(metrics_rows(&run), 400);
    let status = ok(&maple().args(["sweep", "status"]).arg(&long).output().unwrap());
    assert!(status.contains("1 run(s) (1 finished)"), "{status}");
    let _ = run_dir(&long_runs, "maple-");
    std::fs::remove_dir_all(dir).unwrap();
}
