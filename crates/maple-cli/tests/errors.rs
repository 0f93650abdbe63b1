//! The binary's error messages, as a person reads them: each error path prints its facts once
//! (no `caused by:` line restating what was said), names the file or directory involved and
//! exits with status 2 — a missing dataset (inspect and train), a truncated HDF5 file, a run
//! directory locked by another process, and an output folder that cannot be written.

mod common;

use std::process::Output;

use common::{dataset, maple, tmp};

/// Stderr of a failed command, after asserting exit status 2 and that no line repeats another
/// line's text (the `error:` / `caused by:` prefixes aside).
fn failed_once(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "exit status {:?}:\n{err}", o.status);
    let facts: Vec<&str> = err
        .lines()
        .filter_map(|l| l.strip_prefix("error: ").or_else(|| l.strip_prefix("  caused by: ")))
        .collect();
    assert!(!facts.is_empty(), "no error line:\n{err}");
    for (i, a) in facts.iter().enumerate() {
        for (j, b) in facts.iter().enumerate() {
            assert!(i == j || !b.contains(a.trim()), "line {j} repeats line {i}:\n{err}");
        }
    }
    err
}

#[test]
fn missing_and_truncated_datasets_are_said_once() {
    let dir = tmp("errors", "data");
    let err = failed_once(&maple().args(["inspect", "/nonexistent.hdf5"]).output().unwrap());
    assert!(err.contains("/nonexistent.hdf5") && err.contains("No such file"), "{err}");
    let out = dir.join("run");
    let o = maple()
        .args(["train", "--algo", "maple", "--env", "hopper", "--dataset", "/nonexistent.hdf5"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = failed_once(&o);
    assert!(err.contains("/nonexistent.hdf5"), "{err}");
    // An HDF5 signature and then nothing.
    let cut = dir.join("hopper-random.hdf5");
    std::fs::write(&cut, b"\x89HDF\r\n\x1a\n\0\0\0\0").unwrap();
    let err = failed_once(&maple().arg("inspect").arg(&cut).output().unwrap());
    assert!(err.contains("hopper-random.hdf5"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_locked_run_and_an_unwritable_output_are_said_once() {
    let dir = tmp("errors", "lock");
    let data = dataset(&dir);
    let out = dir.join("held");
    std::fs::create_dir_all(&out).unwrap();
    // This test process holds the run directory's lock, as a running `maple train` would.
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(out.join(".lock"))
        .unwrap();
    lock.try_lock().unwrap();
    std::fs::write(out.join(".lock"), "pid 4242 on testhost since unix time 0\n").unwrap();
    let train = |out: &std::path::Path| {
        maple()
            .args(["train", "--algo", "sac-offline", "--env", "hopper", "--dataset"])
            .arg(&data)
            .args(common::TINY_FLAGS)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let err = failed_once(&train(&out));
    assert!(err.contains("pid 4242") && err.contains("held"), "{err}");
    drop(lock);
    // A file where the run directory should be.
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let err = failed_once(&train(&file.join("run")));
    assert!(err.contains("a-file"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
