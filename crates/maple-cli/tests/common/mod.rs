//! What the end-to-end tests of the `maple` binary share: the binary at one thread, scratch
//! folders, output checks, a tiny random Hopper dataset and the sweep settings of a tiny run.
#![allow(dead_code)] // each test file uses a subset

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `maple` binary under test, at one engine thread.
pub fn maple() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_maple"));
    c.arg("--threads").arg("1");
    c
}

/// A fresh scratch folder for test `name` of file `file`.
pub fn tmp(file: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-{file}-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Stdout and stderr together.
pub fn both(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// [`both`], after asserting that the command succeeded.
pub fn ok(o: &Output) -> String {
    let t = both(o);
    assert!(o.status.success(), "failed ({}):\n{t}", o.status);
    t
}

/// 2,000 steps of a random Hopper policy, written to `dir/hopper-random.hdf5`.
pub fn dataset(dir: &Path) -> PathBuf {
    let path = dir.join("hopper-random.hdf5");
    let o = maple()
        .args(["collect", "--env", "hopper", "--kind", "random", "--steps", "2000", "--out"])
        .arg(&path)
        .output()
        .unwrap();
    ok(&o);
    path
}

/// Sweep-file settings (a `[base]` table's lines) of a run that takes about a second.
pub const TINY: &str = r#"
kind = "random"
reduced = true
updates = 5
rollout_batch = 50
eval_episodes = 1
models = 3
dynamics_max_epochs = 1
set = ["eval_max_steps=20", "model_pool_rows=500", "rnn_hidden=8", "mlp_hidden=[16]", "batch_rows=16"]
"#;

/// The same tiny run as `maple train` flags.
pub const TINY_FLAGS: &[&str] = &[
    "--reduced",
    "--updates",
    "5",
    "--rollout-batch",
    "50",
    "--eval-episodes",
    "1",
    "--models",
    "3",
    "--dynamics-max-epochs",
    "1",
    "--set",
    "eval_max_steps=20",
    "--set",
    "model_pool_rows=500",
    "--set",
    "rnn_hidden=8",
    "--set",
    "mlp_hidden=[16]",
    "--set",
    "batch_rows=16",
];

/// `maple train --algo ALGO` on `data` into `run` for 2 epochs of the [`TINY_FLAGS`] run, plus
/// `extra` flags; the output, whether it succeeded or not.
pub fn train_tiny(data: &Path, run: &Path, algo: &str, extra: &[&str]) -> Output {
    maple()
        .args(["train", "--algo", algo, "--env", "hopper", "--epochs", "2", "--quiet"])
        .arg("--dataset")
        .arg(data)
        .arg("--out")
        .arg(run)
        .args(TINY_FLAGS)
        .args(extra)
        .output()
        .unwrap()
}
