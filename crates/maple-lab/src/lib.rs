//! The laboratory around the runs: what a researcher does with run directories once
//! `maple train` has written them, as a library that the `maple` binary, `maple_rs` and tests
//! call alike.
//!
//! - [`report`]: runs grouped by (task, dataset, algorithm, settings), their learning curves and
//!   final scores, the behaviour data's score and the paper's Table 2 beside them, diagnostics,
//!   a plain reading, and the markdown of `maple report` (the binary draws the figures);
//! - [`sweep`]: sweep files (a base request and the axes it varies), their plans (every run,
//!   its identity and where it stands, what the rest would cost) and their cells (Table 3's
//!   task × setting, mean ± s.e. over seeds; the best and the loosest setting).
//!
//! Every file inside a run directory is read through [`maple_train::run::RunRecord`]; the
//! statistics are [`maple_core::stats`].

pub mod error;
#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures;
pub mod report;
pub mod sweep;

pub use error::LabError;
