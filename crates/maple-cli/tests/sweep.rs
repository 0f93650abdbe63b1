//! `maple sweep` and `maple train`'s signals end to end, through the real binary on a tiny
//! random Hopper dataset: planning, the local executor (finished runs skipped, a failing run
//! reported and retried, a locked run left alone), and a run stopped by SIGTERM that writes
//! its checkpoint, exits 143 and resumes to the same metrics as an uninterrupted run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use maple_train::run::RunLock;

mod common;
use common::{TINY, both, dataset, maple, ok};

fn tmp(name: &str) -> PathBuf {
    common::tmp("sweep", name)
}

#[test]
fn a_sweep_plans_runs_skips_finished_reports_failures_and_leaves_locked_runs() {
    let dir = tmp("local");
    let data = dataset(&dir);
    let sweep = dir.join("s.toml");
    let text = format!(
        "dir = {:?}\n[base]\nenv = \"hopper\"\nepochs = 2\n{TINY}\n[axes]\nseed = [0]\n[[zip]]\n\
         algo = [\"maple\", \"sac-offline\", \"mopo\"]\ndataset = [{:?}, {:?}, {:?}]\n",
        dir.join("runs"),
        data,
        data,
        dir.join("missing.hdf5")
    );
    std::fs::write(&sweep, text).unwrap();
    let plan = ok(&maple().args(["sweep", "plan"]).arg(&sweep).output().unwrap());
    assert!(plan.contains("3 run(s) (3 new)"), "{plan}");
    assert!(plan.contains("missing.hdf5 does not exist"), "{plan}");
    assert!(plan.contains("no time estimate"), "{plan}");
    // One run fails (its dataset is missing); the others train; the sweep exits non-zero.
    let o = maple()
        .args(["sweep", "run", "--jobs", "2", "--threads-per-job", "1"])
        .arg(&sweep)
        .output()
        .unwrap();
    let out = both(&o);
    assert!(!o.status.success(), "{out}");
    assert!(out.contains("2 run(s) trained to the end, 0 stopped, 1 failed"), "{out}");
    assert!(out.contains("failed: mopo-missing-s0"), "{out}");
    let plan = ok(&maple().args(["sweep", "plan"]).arg(&sweep).output().unwrap());
    assert!(plan.contains("2 finished") && plan.contains("1 failed"), "{plan}");
    assert!(plan.contains("last error:") && plan.contains("missing.hdf5"), "{plan}");
    assert!(plan.contains("cost: 1 run(s), 2 epoch(s) left ≈"), "measured rates: {plan}");
    // Another sweep, nothing measured: no estimate, unless it borrows this one's rates.
    let other = dir.join("other.toml");
    let text = format!(
        "dir = {:?}\n[base]\nenv = \"hopper\"\nepochs = 2\nalgo = \"maple\"\ndataset = {:?}\n{TINY}\n\
         [axes]\nseed = [5, 6]\n",
        dir.join("other-runs"),
        data
    );
    std::fs::write(&other, text).unwrap();
    let plan = ok(&maple().args(["sweep", "plan"]).arg(&other).output().unwrap());
    assert!(plan.contains("no time estimate"), "{plan}");
    let plan = ok(&maple()
        .args(["sweep", "plan", "--jobs", "2", "--rates-from"])
        .arg(dir.join("runs"))
        .arg(&other)
        .output()
        .unwrap());
    assert!(plan.contains("cost: 2 run(s), 4 epoch(s) left ≈"), "{plan}");
    assert!(plan.contains("and 2 of --rates-from"), "{plan}");
    // Again: the finished runs are not retrained, the failed one is retried.
    let o = maple().args(["sweep", "run"]).arg(&sweep).output().unwrap();
    let out = both(&o);
    assert!(out.contains("2 finished already, 1 to train"), "{out}");
    assert!(out.contains("0 run(s) trained to the end, 0 stopped, 1 failed"), "{out}");
    // A run another process holds is left to it.
    let runs: Vec<PathBuf> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("mopo-")))
        .collect();
    let mopo = runs.first().cloned().unwrap_or_else(|| dir.join("runs").join("none"));
    let id = mopo.file_name().unwrap().to_string_lossy().to_string();
    let lock = RunLock::acquire(&mopo).unwrap();
    let plan = ok(&maple().args(["sweep", "plan"]).arg(&sweep).output().unwrap());
    assert!(plan.contains(&format!("running          {id}")), "{plan}");
    let out = ok(&maple().args(["sweep", "run"]).arg(&sweep).output().unwrap());
    assert!(out.contains("skipped (being trained by pid") && out.contains("0 to train"), "{out}");
    drop(lock);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_runs_of_a_sweep_share_one_ensemble_per_data_and_fit_settings() {
    let dir = tmp("store");
    let data = dataset(&dir);
    let sweep = dir.join("s.toml");
    // Two seeds (the model's seed follows the run's) and two penalty weights: four runs, two
    // models, each shared by the two runs of its seed.
    let text = format!(
        "dir = {:?}\n[base]\nenv = \"hopper\"\nalgo = \"maple\"\nepochs = 1\ndataset = {:?}\n\
         {TINY}\n[axes]\nseed = [0, 1]\n\"set.lambda\" = [0.25, 1.0]\n",
        dir.join("runs"),
        data
    );
    std::fs::write(&sweep, text).unwrap();
    let plan = ok(&maple().args(["sweep", "plan"]).arg(&sweep).output().unwrap());
    assert!(plan.contains("ensembles: 2 distinct for the 4 run(s) with a model"), "{plan}");
    let o = maple()
        .args(["sweep", "run", "--jobs", "2", "--threads-per-job", "1"])
        .arg(&sweep)
        .output()
        .unwrap();
    let out = both(&o);
    assert!(o.status.success() && out.contains("4 run(s) trained to the end"), "{out}");
    let store = dir.join("runs/.sweep/ensembles");
    let entries: Vec<PathBuf> =
        std::fs::read_dir(&store).unwrap().flatten().map(|e| e.path()).collect();
    assert_eq!(entries.len(), 2, "one fit per model seed: {entries:?}");
    let fitted: Vec<Vec<u8>> =
        entries.iter().map(|e| std::fs::read(e.join("ensemble.safetensors")).unwrap()).collect();
    assert_ne!(fitted[0], fitted[1]);
    let mut per_entry = [0; 2];
    for e in std::fs::read_dir(dir.join("runs")).unwrap().flatten() {
        let r = e.path();
        if !r.join("config.toml").is_file() {
            continue;
        }
        let own = std::fs::read(r.join("dynamics/ensemble.safetensors")).unwrap();
        let k = fitted.iter().position(|f| *f == own).expect("a run's ensemble is a stored one");
        per_entry[k] += 1;
    }
    assert_eq!(per_entry, [2, 2], "each stored ensemble serves the two runs of its seed");
    std::fs::remove_dir_all(dir).unwrap();
}

fn metrics_without_time(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..head.len()).filter(|&i| !head[i].starts_with("time/")).collect();
    text.lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

#[test]
fn sigterm_stops_a_run_with_a_checkpoint_and_the_same_command_resumes_it() {
    let dir = tmp("signal");
    let data = dataset(&dir);
    let train = |out: &Path| {
        let mut c = maple();
        c.args(["train", "--algo", "maple", "--env", "hopper", "--dataset"]).arg(&data);
        c.args(["--kind", "random", "--reduced", "--epochs", "40", "--updates", "5"]);
        c.args(["--rollout-batch", "50", "--eval-episodes", "1", "--models", "3"]);
        c.args(["--dynamics-max-epochs", "1", "--checkpoint-every", "100", "--seed", "3"]);
        for s in ["eval_max_steps=20", "model_pool_rows=500", "rnn_hidden=8", "batch_rows=16"] {
            c.args(["--set", s]);
        }
        c.arg("--out").arg(out);
        c
    };
    let straight = dir.join("straight");
    ok(&train(&straight).output().unwrap());
    let cut = dir.join("cut");
    let mut child = train(&cut)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the first epochs, then SIGTERM.
    let t0 = Instant::now();
    while std::fs::read_to_string(cut.join("metrics.csv")).map_or(0, |t| t.lines().count()) < 3 {
        assert!(t0.elapsed() < Duration::from_secs(300), "no epoch in 5 minutes");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before the signal");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(143), "exit status 128 + SIGTERM");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("meta.json")).unwrap()).unwrap();
    let done = meta["epochs_done"].as_u64().unwrap();
    assert!((2..40).contains(&done), "stopped after epoch {done}");
    assert_eq!(meta["status"], "stopped");
    // The schedule's cadence (100) wrote none: this checkpoint is the signal's.
    assert!(cut.join(format!("checkpoints/epoch-{done:04}")).is_dir());
    // The same command resumes it, to the uninterrupted run's numbers.
    let out = ok(&train(&cut).output().unwrap());
    assert!(out.contains("resuming it"), "{out}");
    assert_eq!(metrics_without_time(&cut), metrics_without_time(&straight));
    std::fs::remove_dir_all(dir).unwrap();
}
