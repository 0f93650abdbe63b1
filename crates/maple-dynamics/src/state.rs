//! The fit's loop state: everything the next epoch needs (the trainer, every member's
//! generator and bootstrap sample, the best holdout values, epochs and snapshot, the counters
//! and the report so far). [`crate::resume`] saves and loads it.

use maple_core::Rng;

use crate::config::DynamicsConfig;
use crate::data::{Index, Split, TrainingData, bootstrap};
use crate::error::Result;
use crate::report::{FitReport, StopReason};
use crate::trainer::EnsembleTrainer;

/// See the module docs.
pub(crate) struct LoopState {
    pub trainer: EnsembleTrainer,
    /// `[member]` generators: the bootstrap draw, then the per-epoch shuffles.
    pub rngs: Vec<Rng>,
    /// `[member]` bootstrap samples (shuffled every epoch).
    pub idx: Vec<Vec<Index>>,
    /// `[member]` best holdout MSE so far (reference: initial 1e10).
    pub best: Vec<f32>,
    /// `[member]` epoch of the best.
    pub best_epoch: Vec<usize>,
    /// `[member, member_len]` weights at the best (the shared bounds keep their final values).
    pub snapshot: Vec<f32>,
    pub epochs_since_update: usize,
    /// Epochs completed.
    pub epoch: usize,
    pub report: FitReport,
    /// Wall time before this process (loaded) / up to now (saved).
    pub wall_secs: f64,
}

impl LoopState {
    /// A fit's state before its first epoch. Seed split: stream 0 of `root` is the holdout
    /// permutation ([`Split::new`]), 1 the initial weights (member e: `1.fork(e)`), `2 + e`
    /// member e's bootstrap draw and per-epoch shuffles.
    /// `root` is `Rng::new(cfg.seed)`, the generator [`EnsembleTrainer::new`] forks too.
    pub fn fresh(
        data: &TrainingData,
        cfg: &DynamicsConfig,
        split: &Split,
        root: &Rng,
    ) -> Result<Self> {
        let k = cfg.members;
        let batch = cfg.batch_size.min(split.n_train);
        let trainer = EnsembleTrainer::new(cfg, data.obs_dim, data.act_dim, batch)?;
        let mut rngs: Vec<Rng> = (0..k).map(|e| root.fork(2 + e as u64)).collect();
        let idx = bootstrap(&mut rngs, split.n_train);
        let snapshot = trainer.net.params.clone();
        let report = FitReport {
            members: k,
            elites: Vec::new(),
            epochs: 0,
            steps: 0,
            train_loss: Vec::new(),
            holdout_mse: Vec::new(),
            best_epoch: Vec::new(),
            final_holdout_mse: Vec::new(),
            stop: StopReason::MaxEpochs,
            wall_secs: 0.0,
            epoch_secs: Vec::new(),
            train_rows: split.n_train,
            holdout_rows: split.hold.len(),
            holdout_indices: split.hold.clone(),
            dropped_nonfinite: data.dropped_nonfinite,
            fingerprint: None,
        };
        Ok(LoopState {
            trainer,
            rngs,
            idx,
            best: vec![1e10; k],
            best_epoch: vec![0; k],
            snapshot,
            epochs_since_update: 0,
            epoch: 0,
            report,
            wall_secs: 0.0,
        })
    }

    /// Keeps the members whose holdout MSE `mse` improved on their best by more than
    /// `threshold` (relative): their best, epoch and snapshot. Returns how many did, and counts
    /// the epochs without any.
    pub fn keep_best(&mut self, mse: &[f32], threshold: f32) -> usize {
        let ml = self.trainer.layout.member_len;
        let mut improved = 0;
        for (e, &m) in mse.iter().enumerate() {
            let gain = (self.best[e] - m) / self.best[e];
            if gain > threshold {
                self.best[e] = m;
                self.best_epoch[e] = self.epoch;
                self.snapshot[e * ml..(e + 1) * ml].copy_from_slice(self.trainer.net.member(e));
                improved += 1;
            }
        }
        if improved > 0 {
            self.epochs_since_update = 0;
        } else {
            self.epochs_since_update += 1;
        }
        improved
    }
}
