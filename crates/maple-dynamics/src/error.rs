//! The crate's error type: every "this cannot work" case with what to change.

use std::path::PathBuf;

/// Everything that can go wrong while fitting, loading or querying a dynamics ensemble.
#[derive(Debug, thiserror::Error)]
pub enum DynamicsError {
    /// A configuration value is out of range; `field` names it, `reason` says what is allowed.
    #[error("invalid dynamics config: `{field}` {reason}")]
    Config {
        /// The offending field.
        field: &'static str,
        /// What is wrong and what would work.
        reason: String,
    },
    /// An array does not have the shape the model expects.
    #[error("shape mismatch in {what}: expected {expected}, found {found}")]
    Shape {
        /// Which array (e.g. `observations`, `actions`, `checkpoint obs_dim`).
        what: String,
        /// The expected shape or width.
        expected: String,
        /// What was given.
        found: String,
    },
    /// Rows with NaN or ±inf values were found and `drop_nonfinite` is off.
    #[error(
        "{rows} of {total} transitions contain NaN/inf (observations: {observations}, actions: \
         {actions}, rewards: {rewards}, next observations: {next_observations}; first at row \
         {first_row}); clean the data or set drop_nonfinite (CLI: --drop-nonfinite) to drop them"
    )]
    NonFinite {
        /// Rows with at least one non-finite value.
        rows: usize,
        /// All rows.
        total: usize,
        /// Rows with a non-finite observation value.
        observations: usize,
        /// Rows with a non-finite action value.
        actions: usize,
        /// Rows with a non-finite reward.
        rewards: usize,
        /// Rows with a non-finite next-observation value.
        next_observations: usize,
        /// Index of the first such row.
        first_row: usize,
    },
    /// Too few rows to hold out a validation split and still train.
    #[error(
        "dataset too small: {rows} usable transitions, holdout needs {holdout} and training at \
         least {min_train}; lower the holdout size (CLI: --holdout) or use more data"
    )]
    TooSmall {
        /// Usable rows (after dropping non-finite ones).
        rows: usize,
        /// Rows the holdout takes.
        holdout: usize,
        /// Minimum training rows.
        min_train: usize,
    },
    /// The loss became NaN or infinite: training diverged. Nothing was written.
    #[error(
        "fit diverged: member {member} loss is {loss} at epoch {epoch}, step {step}; try a lower \
         learning rate or check the data scale (no checkpoint was written)"
    )]
    Diverged {
        /// Epoch (0-based).
        epoch: usize,
        /// Step within the epoch (0-based).
        step: usize,
        /// The member whose loss is not finite (or `usize::MAX` for the holdout MSE).
        member: usize,
        /// The loss value.
        loss: f32,
    },
    /// A checkpoint is missing something or was written for something else.
    #[error("dynamics checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A saved fit state (`fit_resumable`'s folder) was written for another fit: another
    /// config, other training data, or more epochs than this fit's `max_epochs`.
    #[error(
        "fit state {path} belongs to another fit: {differs}; resume with the config and data it \
         was saved for, or delete the folder to start from epoch 0"
    )]
    StateMismatch {
        /// The state folder.
        path: PathBuf,
        /// What differs (config fields with both values, the data digest, the epochs).
        differs: String,
    },
    /// The engine could not read or write a checkpoint.
    #[error(transparent)]
    Nn(#[from] maple_nn::NnError),
    /// A file could not be written.
    #[error(transparent)]
    Fs(#[from] maple_core::FsError),
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// `Result` with [`DynamicsError`].
pub type Result<T, E = DynamicsError> = std::result::Result<T, E>;
