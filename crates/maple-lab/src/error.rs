//! The laboratory's error type.

use std::path::PathBuf;

use maple_train::RunError;

/// What can go wrong in reading runs, sweep files and plans.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// A file or folder could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What failed, and why.
        reason: String,
    },
    /// A sweep file that is not valid TOML or breaks a rule of the format.
    #[error("sweep file {path}: {reason}")]
    SweepFile {
        /// The sweep file.
        path: PathBuf,
        /// What is wrong, and where.
        reason: String,
    },
    /// A point of a sweep that does not make a valid run request, or whose run directory
    /// cannot be read.
    #[error("{what}: {cause}")]
    Run {
        /// The run (`run 3 (horizon=5 seed=0)`).
        what: String,
        /// Why.
        cause: RunError,
    },
    /// An anchor curve that is not a CSV with `epoch` and `mean` columns of numbers.
    #[error("{path}: {reason}")]
    Anchor {
        /// The CSV file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A folder given to a report that is missing or holds no run directory.
    #[error("{path}: {reason}")]
    NoRuns {
        /// The folder.
        path: PathBuf,
        /// `no such directory`, or how deep it was searched.
        reason: &'static str,
    },
}

impl LabError {
    /// An I/O failure on `path`: `what` was being done (`reading`, `creating`).
    pub fn io(path: &std::path::Path, what: &str, e: impl std::fmt::Display) -> LabError {
        LabError::Io { path: path.to_path_buf(), reason: format!("{what}: {e}") }
    }
}
