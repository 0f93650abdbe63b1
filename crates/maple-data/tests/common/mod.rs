//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// A committed fixture (see `tests/fixtures/make_fixtures.py`).
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// `obs[i, j]` of the fixtures.
pub fn obs(i: usize, j: usize) -> f32 {
    (i as f64 + j as f64 / 100.0) as f32
}

/// `action[i, k]` of the fixtures.
pub fn act(i: usize, k: usize) -> f32 {
    (-(i as f64 + k as f64 / 10.0) / 100.0) as f32
}

/// A fresh temporary folder, unique to this process and `tag`.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-data-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
