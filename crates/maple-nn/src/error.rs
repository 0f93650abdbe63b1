//! The engine's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `maple-nn` outside of programming errors.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// Two parameter layouts that must match do not.
    #[error("parameter layout mismatch: {0}")]
    Layout(String),
    /// A checkpoint could not be written.
    #[error(transparent)]
    Write(#[from] maple_core::FsError),
    /// A checkpoint could not be read.
    #[error("cannot read checkpoint {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A checkpoint is not a valid safetensors file or lacks what is expected.
    #[error("checkpoint {path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, e.g. a missing tensor or a shape mismatch.
        reason: String,
    },
}
