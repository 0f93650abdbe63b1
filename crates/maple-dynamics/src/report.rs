//! What a fit did ([`FitReport`], written as `fit_report.json`) and why it stopped.

use serde::{Deserialize, Serialize};

/// Why fitting stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// No member improved for more than `patience` consecutive epochs.
    EarlyStopped,
    /// `max_epochs` reached.
    MaxEpochs,
    /// `max_wall_secs` exceeded.
    WallTime,
    /// The observer asked to stop (e.g. Ctrl-C, or a benchmark that runs a few steps).
    Interrupted,
}

/// Everything a fit did, written to the run directory as `fit_report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Members K.
    pub members: usize,
    /// The elites, best first (lowest final holdout MSE).
    pub elites: Vec<usize>,
    /// Epochs run (the last possibly partial when interrupted).
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// `[epoch][member]`: mean training loss `mean((μ−y)²e^{−lv}) + mean(lv)` over the epoch's
    /// steps (no decay or bound terms).
    pub train_loss: Vec<Vec<f32>>,
    /// `[epoch][member]`: holdout MSE of the mean (target units², no variance term).
    pub holdout_mse: Vec<Vec<f32>>,
    /// `[member]`: epoch of the restored snapshot.
    pub best_epoch: Vec<usize>,
    /// `[member]`: holdout MSE of the restored snapshot (what elites are chosen by).
    pub final_holdout_mse: Vec<f32>,
    /// Why it stopped.
    pub stop: StopReason,
    /// Wall time of the whole fit (seconds).
    pub wall_secs: f64,
    /// `[epoch]`: wall time of each epoch (training steps + holdout evaluation, seconds).
    pub epoch_secs: Vec<f64>,
    /// Training rows (before bootstrap).
    pub train_rows: usize,
    /// Holdout rows.
    pub holdout_rows: usize,
    /// Rows of the usable data (indices into [`TrainingData::source`](crate::TrainingData::source) order) in the holdout.
    pub holdout_indices: Vec<usize>,
    /// Transitions dropped for NaN/inf.
    pub dropped_nonfinite: usize,
    /// The dataset fingerprint, when the caller gave one ([`crate::fingerprint`]).
    pub fingerprint: Option<String>,
}
