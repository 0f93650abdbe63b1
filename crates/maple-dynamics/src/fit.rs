//! Fitting: data preparation (targets, NaN/inf rows), the holdout split, the input scaler,
//! bootstrap minibatches, per-member parallel training steps, per-epoch holdout MSE, best
//! snapshots, early stopping and elite selection — in the order of the reference
//! (`bnn.py::train` in MOPO/MAPLE).

use std::path::Path;
use std::time::Instant;

use maple_core::Rng;
use maple_data::{Normalizer, Transitions};
use maple_nn::Adam;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::DynamicsConfig;
use crate::ensemble::Ensemble;
use crate::error::{DynamicsError, Result};
use crate::net::{Layout, MemberWork, Net};
use crate::resume::{self, Identity, LoopState};

/// Model inputs and targets built from transitions: `x = [s, a]`, `y = [r, s′ − s]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingData {
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// `[N, S + A]` raw (not standardised) inputs.
    pub inputs: Vec<f32>,
    /// `[N, 1 + S]` targets: reward, then `s′ − s`.
    pub targets: Vec<f32>,
    /// Transitions dropped because they held NaN/inf (only with `drop_nonfinite`).
    pub dropped_nonfinite: usize,
    /// `[N]` index in the given transitions of each kept row.
    pub source: Vec<usize>,
}

impl TrainingData {
    /// Rows N.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// Whether N = 0.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// Builds inputs and targets, checking every column's shape and every value's finiteness.
    /// Rows with NaN/inf fail with [`DynamicsError::NonFinite`] (counts per column) unless
    /// `drop_nonfinite`, which drops them and records how many.
    pub fn from_transitions(t: &Transitions, drop_nonfinite: bool) -> Result<Self> {
        let (s, a, m) = (t.obs_dim, t.act_dim, t.rewards.len());
        let shape = |what: &str, expected: usize, found: usize| DynamicsError::Shape {
            what: what.into(),
            expected: format!("{expected} values ([{m}, ·])"),
            found: format!("{found} values"),
        };
        if s == 0 || a == 0 {
            return Err(DynamicsError::Shape {
                what: "transitions".into(),
                expected: "obs_dim > 0 and act_dim > 0".into(),
                found: format!("obs_dim {s}, act_dim {a}"),
            });
        }
        if t.observations.len() != m * s {
            return Err(shape("observations", m * s, t.observations.len()));
        }
        if t.next_observations.len() != m * s {
            return Err(shape("next_observations", m * s, t.next_observations.len()));
        }
        if t.actions.len() != m * a {
            return Err(shape("actions", m * a, t.actions.len()));
        }
        let bad = |v: &[f32]| v.iter().any(|x| !x.is_finite());
        let (mut n_obs, mut n_act, mut n_rew, mut n_next, mut rows) = (0, 0, 0, 0, 0);
        let mut first = None;
        let mut keep = Vec::with_capacity(m);
        for i in 0..m {
            let (bo, ba) = (bad(t.observation(i)), bad(t.action(i)));
            let (br, bn) = (!t.rewards[i].is_finite(), bad(t.next_observation(i)));
            n_obs += bo as usize;
            n_act += ba as usize;
            n_rew += br as usize;
            n_next += bn as usize;
            if bo || ba || br || bn {
                rows += 1;
                first.get_or_insert(i);
            } else {
                keep.push(i);
            }
        }
        if rows > 0 && !drop_nonfinite {
            return Err(DynamicsError::NonFinite {
                rows,
                total: m,
                observations: n_obs,
                actions: n_act,
                rewards: n_rew,
                next_observations: n_next,
                first_row: first.unwrap_or(0),
            });
        }
        let (i_dim, o_dim) = (s + a, 1 + s);
        let mut inputs = Vec::with_capacity(keep.len() * i_dim);
        let mut targets = Vec::with_capacity(keep.len() * o_dim);
        for &i in &keep {
            inputs.extend_from_slice(t.observation(i));
            inputs.extend_from_slice(t.action(i));
            targets.push(t.rewards[i]);
            targets.extend(t.next_observation(i).iter().zip(t.observation(i)).map(|(n, o)| n - o));
        }
        Ok(TrainingData {
            obs_dim: s,
            act_dim: a,
            inputs,
            targets,
            dropped_nonfinite: rows,
            source: keep,
        })
    }
}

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
    /// Rows of the usable data (indices into [`TrainingData::source`] order) in the holdout.
    pub holdout_indices: Vec<usize>,
    /// Transitions dropped for NaN/inf.
    pub dropped_nonfinite: usize,
    /// The dataset fingerprint, when the caller gave one ([`crate::fingerprint`]).
    pub fingerprint: Option<String>,
}

/// Said once, before the first step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitStart {
    /// Training rows.
    pub train_rows: usize,
    /// Holdout rows.
    pub holdout_rows: usize,
    /// Steps per epoch (`ceil(train_rows / batch)`).
    pub steps_per_epoch: usize,
    /// The epoch cap, if any.
    pub max_epochs: Option<usize>,
}

/// Said after every epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochLog {
    /// Epoch (0-based).
    pub epoch: usize,
    /// `[member]` mean training loss.
    pub train_loss: Vec<f32>,
    /// `[member]` holdout MSE.
    pub holdout_mse: Vec<f32>,
    /// Members that improved this epoch.
    pub improved: usize,
    /// Consecutive epochs without improvement.
    pub epochs_since_update: usize,
    /// Seconds this epoch took.
    pub secs: f64,
}

/// Progress hooks (a progress bar, a log, an interrupt flag). Every method has a no-op default.
pub trait FitObserver {
    /// Before the first step.
    fn on_start(&mut self, _info: &FitStart) {}
    /// After every optimiser step; return `false` to stop (the best snapshots are restored and
    /// elites chosen as usual; [`StopReason::Interrupted`]).
    fn on_step(&mut self, _epoch: usize, _step: usize) -> bool {
        true
    }
    /// After every epoch's holdout evaluation.
    fn on_epoch(&mut self, _log: &EpochLog) {}
    /// Once, right after [`FitObserver::on_start`], when [`fit_resumable`] continues from a
    /// saved state: `epochs_done` epochs are done, the next one run is `epochs_done` (0-based).
    fn on_resume(&mut self, _epochs_done: usize) {}
}

/// An observer that does nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;
impl FitObserver for Silent {}

/// Rows per member per epoch are its bootstrap sample of `N_train` indices (`u32`: 4 B per
/// index keeps a 2M-row, 20-member bootstrap at 160 MB).
/// A row index of the training data (`u32`: half the memory of `usize` per bootstrap entry).
pub type Index = u32;

/// Fits an ensemble on `data` with `cfg` (see the module doc for the order of operations and
/// `docs/DYNAMICS.md` for the seed split). Deterministic for a seed: identical bits whatever
/// the thread count. Neither reads nor writes a resumable state ([`fit_resumable`] does).
pub fn fit(
    data: &TrainingData,
    cfg: &DynamicsConfig,
    observer: &mut dyn FitObserver,
) -> Result<(Ensemble, FitReport)> {
    fit_resumable(data, cfg, observer, None, 0)
}

/// [`fit`], resumable: with a `state_dir` and `every > 0`, everything the next epoch needs
/// (parameters, bounds, every Adam state, every member's generator and bootstrap vector, the
/// best values, epochs and snapshot, the counters and the report so far) is written into
/// `state_dir/epoch-EEEEEE/` after every `every` complete epochs and after the last complete
/// one (never mid-epoch; a temporary folder renamed into place, only the newest kept). Called
/// again with the same folder, it continues from the newest complete state (telling
/// [`FitObserver::on_resume`]) and ends bitwise identical to an uninterrupted fit (ensemble,
/// elites, report except wall times). A state saved for another config (run caps
/// `max_epochs`/`max_wall_secs` aside) or other data, or one past `max_epochs`, is refused
/// with [`DynamicsError::StateMismatch`]. With `state_dir` `None`, `every` is ignored and
/// nothing is read or written; with `every == 0` a state is still resumed from but none is
/// written. `max_wall_secs` counts this call's time only.
pub fn fit_resumable(
    data: &TrainingData,
    cfg: &DynamicsConfig,
    observer: &mut dyn FitObserver,
    state_dir: Option<&Path>,
    every: usize,
) -> Result<(Ensemble, FitReport)> {
    cfg.validate()?;
    let start = Instant::now();
    let (s, a) = (data.obs_dim, data.act_dim);
    let (i_dim, o_dim) = (s + a, 1 + s);
    let n = data.len();
    let h = cfg.holdout_size(n);
    if h == 0 || h >= n || n - h < 1 {
        return Err(DynamicsError::TooSmall { rows: n, holdout: h.max(1), min_train: 1 });
    }
    if n > Index::MAX as usize {
        return Err(DynamicsError::Shape {
            what: "training data".into(),
            expected: format!("at most {} rows", Index::MAX),
            found: format!("{n} rows"),
        });
    }
    // Seed split: stream 0 = holdout permutation, 1 = initial weights (member e: 1.fork(e)),
    // 2 + e = member e's bootstrap draw and per-epoch shuffles.
    let root = Rng::new(cfg.seed);
    let mut perm: Vec<usize> = (0..n).collect();
    root.fork(0).shuffle(&mut perm);
    let (hold, train) = perm.split_at(h);
    let n_train = train.len();
    let gather = |rows: &[usize], src: &[f32], d: usize| -> Vec<f32> {
        let mut out = Vec::with_capacity(rows.len() * d);
        for &r in rows {
            out.extend_from_slice(&src[r * d..(r + 1) * d]);
        }
        out
    };
    let mut x_train = gather(train, &data.inputs, i_dim);
    let y_train = gather(train, &data.targets, o_dim);
    let mut x_hold = gather(hold, &data.inputs, i_dim);
    let y_hold = gather(hold, &data.targets, o_dim);
    // The scaler is fitted on the training split only (reference: after the holdout split).
    let scaler = Normalizer::fit(&x_train, i_dim).map_err(|e| DynamicsError::Shape {
        what: "scaler inputs".into(),
        expected: format!("rows of width {i_dim}"),
        found: e.to_string(),
    })?;
    // Width checked by the fit just above; these cannot fail.
    let _ = scaler.transform(&mut x_train);
    let _ = scaler.transform(&mut x_hold);

    let layout = Layout::new(i_dim, o_dim, cfg.hidden_units, cfg.hidden_layers);
    let mut net = Net::zeros(layout.clone(), cfg.members, cfg.max_logvar_init, cfg.min_logvar_init);
    net.init(cfg.init, &root.fork(1));
    let ml = layout.member_len;
    let k = cfg.members;
    let batch = cfg.batch_size.min(n_train);
    let steps_per_epoch = n_train.div_ceil(batch);

    let mut rngs: Vec<Rng> = (0..k).map(|e| root.fork(2 + e as u64)).collect();
    let mut idx: Vec<Vec<Index>> = rngs
        .iter_mut()
        .map(|r| (0..n_train).map(|_| r.below(n_train) as Index).collect())
        .collect();
    let mut trainer = EnsembleTrainer::from_net(net, cfg, batch);
    let mut loss_sum = vec![0.0f64; k];
    let mut hold_mean = vec![0.0f32; k * h * o_dim];
    let mut hold_lv = vec![0.0f32; k * h * o_dim];

    // Best snapshots (reference: initial best 1e10, member weights only; the shared bounds
    // keep their final values).
    let mut best = vec![1e10f32; k];
    let mut best_epoch = vec![0usize; k];
    let mut snapshot = trainer.net.params.clone();
    let mut epochs_since_update = 0usize;

    let mut report = FitReport {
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
        train_rows: n_train,
        holdout_rows: h,
        holdout_indices: hold.to_vec(),
        dropped_nonfinite: data.dropped_nonfinite,
        fingerprint: None,
    };

    let mut epoch = 0usize;
    // Wall time of earlier processes of a resumed fit.
    let mut wall_before = 0.0f64;
    let identity = state_dir.map(|_| Identity::new(cfg, data));
    let resumed = match (state_dir, &identity) {
        (Some(dir), Some(id)) => match resume::newest(dir) {
            Some((_, path)) => {
                let done = resume::load(
                    &path,
                    id,
                    &mut LoopState {
                        trainer: &mut trainer,
                        rngs: &mut rngs,
                        idx: &mut idx,
                        best: &mut best,
                        best_epoch: &mut best_epoch,
                        snapshot: &mut snapshot,
                        epochs_since_update: &mut epochs_since_update,
                        epoch: &mut epoch,
                        report: &mut report,
                        wall_secs: &mut wall_before,
                    },
                )?;
                if let Some(m) = cfg.max_epochs.filter(|&m| done > m) {
                    return Err(DynamicsError::StateMismatch {
                        path,
                        differs: format!(
                            "the state has {done} epochs done, past max_epochs {m} of this fit"
                        ),
                    });
                }
                Some(done)
            }
            None => None,
        },
        _ => None,
    };
    observer.on_start(&FitStart {
        train_rows: n_train,
        holdout_rows: h,
        steps_per_epoch,
        max_epochs: cfg.max_epochs,
    });
    // A resumed fit first asks what the uninterrupted fit asked after that epoch (the wall-time
    // cap aside: it counts this call only).
    let mut pre_stop = None;
    if let Some(done) = resumed {
        observer.on_resume(done);
        if epochs_since_update > cfg.patience {
            pre_stop = Some(StopReason::EarlyStopped);
        } else if cfg.max_epochs.is_some_and(|m| done >= m) {
            pre_stop = Some(StopReason::MaxEpochs);
        }
    }
    let checkpoint = match (state_dir, &identity) {
        (Some(dir), Some(id)) if every > 0 => Some((dir, id)),
        _ => None,
    };
    let stop = 'epochs: loop {
        if let Some(stop) = pre_stop {
            break 'epochs stop;
        }
        let t_epoch = Instant::now();
        idx.par_iter_mut().zip(rngs.par_iter_mut()).for_each(|(ix, r)| r.shuffle(ix));
        loss_sum.fill(0.0);
        let mut steps_done = 0usize;
        let mut interrupted = false;
        for step in 0..steps_per_epoch {
            let pos = step * batch;
            let b = batch.min(n_train - pos);
            let losses = trainer.step(&x_train, &y_train, &idx, pos..pos + b);
            for (e, &l) in losses.iter().enumerate() {
                if !l.is_finite() {
                    return Err(DynamicsError::Diverged { epoch, step, member: e, loss: l });
                }
                loss_sum[e] += l as f64;
            }
            steps_done += 1;
            report.steps += 1;
            if !observer.on_step(epoch, step) {
                interrupted = true;
                break;
            }
        }
        // Holdout MSE of every member (fast inference path, mean only).
        trainer.net.infer_normalized(&x_hold, h, &mut hold_mean, &mut hold_lv);
        let mse = holdout_mse(&hold_mean, &y_hold, k, h, o_dim);
        if let Some((e, &l)) = mse.iter().enumerate().find(|(_, l)| !l.is_finite()) {
            return Err(DynamicsError::Diverged { epoch, step: steps_done, member: e, loss: l });
        }
        let mut improved = 0;
        for e in 0..k {
            let gain = (best[e] - mse[e]) / best[e];
            if gain > cfg.improvement_threshold {
                best[e] = mse[e];
                best_epoch[e] = epoch;
                snapshot[e * ml..(e + 1) * ml].copy_from_slice(trainer.net.member(e));
                improved += 1;
            }
        }
        if improved > 0 {
            epochs_since_update = 0;
        } else {
            epochs_since_update += 1;
        }
        let train_loss: Vec<f32> =
            loss_sum.iter().map(|&s| (s / steps_done.max(1) as f64) as f32).collect();
        let secs = t_epoch.elapsed().as_secs_f64();
        observer.on_epoch(&EpochLog {
            epoch,
            train_loss: train_loss.clone(),
            holdout_mse: mse.clone(),
            improved,
            epochs_since_update,
            secs,
        });
        report.train_loss.push(train_loss);
        report.holdout_mse.push(mse);
        report.epoch_secs.push(secs);
        epoch += 1;
        report.epochs = epoch;
        let stop = if interrupted {
            Some(StopReason::Interrupted)
        } else if epochs_since_update > cfg.patience {
            Some(StopReason::EarlyStopped)
        } else if cfg.max_epochs.is_some_and(|m| epoch >= m) {
            Some(StopReason::MaxEpochs)
        } else if cfg.max_wall_secs.is_some_and(|t| start.elapsed().as_secs_f64() > t) {
            Some(StopReason::WallTime)
        } else {
            None
        };
        // The state after a complete epoch: every `every` epochs and after the last one.
        if let Some((dir, id)) = checkpoint
            && !interrupted
            && (epoch.is_multiple_of(every) || stop.is_some())
        {
            let mut wall = wall_before + start.elapsed().as_secs_f64();
            resume::save(
                dir,
                id,
                &LoopState {
                    trainer: &mut trainer,
                    rngs: &mut rngs,
                    idx: &mut idx,
                    best: &mut best,
                    best_epoch: &mut best_epoch,
                    snapshot: &mut snapshot,
                    epochs_since_update: &mut epochs_since_update,
                    epoch: &mut epoch,
                    report: &mut report,
                    wall_secs: &mut wall,
                },
            )?;
        }
        if let Some(stop) = stop {
            break 'epochs stop;
        }
    };
    // Restore every member's best snapshot, then choose elites on the holdout.
    let mut net = trainer.net;
    net.params.copy_from_slice(&snapshot);
    net.infer_normalized(&x_hold, h, &mut hold_mean, &mut hold_lv);
    let final_mse = holdout_mse(&hold_mean, &y_hold, k, h, o_dim);
    let elites = lowest(&final_mse, cfg.elites);
    report.stop = stop;
    report.best_epoch = best_epoch;
    report.final_holdout_mse = final_mse;
    report.elites = elites.clone();
    report.wall_secs = wall_before + start.elapsed().as_secs_f64();
    let ensemble = Ensemble::from_parts(cfg.clone(), s, a, net, scaler, elites);
    Ok((ensemble, report))
}

/// One minibatch training step of the whole ensemble, the step [`fit`] repeats: every member,
/// in parallel, gathers its own rows of the (standardised) inputs and targets, runs forward,
/// the Gaussian NLL with the soft log-variance bounds and the per-layer L2 decay, backward and
/// its own Adam step; then the shared log-variance bounds take one Adam step on the sum of the
/// members' gradients (in member order) plus the bound regulariser. Built on its own
/// ([`EnsembleTrainer::new`]) it holds a freshly initialised ensemble, for benchmarks
/// (`maple bench`'s `ensemble_train`) and tests of the step alone.
pub struct EnsembleTrainer {
    pub(crate) layout: Layout,
    pub(crate) net: Net,
    decay: Vec<f32>,
    reg: f32,
    works: Vec<MemberWork>,
    pub(crate) adams: Vec<Adam>,
    pub(crate) adam_max: Adam,
    pub(crate) adam_min: Adam,
    gmax: Vec<f32>,
    gmin: Vec<f32>,
    losses: Vec<f32>,
}

impl std::fmt::Debug for EnsembleTrainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnsembleTrainer")
            .field("members", &self.net.members)
            .finish_non_exhaustive()
    }
}

impl EnsembleTrainer {
    /// `cfg`'s ensemble for `obs_dim`-dimensional observations and `act_dim` actions (inputs
    /// `S + A`, targets `1 + S`), initialised as [`fit`] initialises it (stream 1 of
    /// `cfg.seed`), with buffers for minibatches of up to `batch` rows per member.
    pub fn new(cfg: &DynamicsConfig, obs_dim: usize, act_dim: usize, batch: usize) -> Result<Self> {
        cfg.validate()?;
        let layout =
            Layout::new(obs_dim + act_dim, 1 + obs_dim, cfg.hidden_units, cfg.hidden_layers);
        let mut net = Net::zeros(layout, cfg.members, cfg.max_logvar_init, cfg.min_logvar_init);
        net.init(cfg.init, &Rng::new(cfg.seed).fork(1));
        Ok(Self::from_net(net, cfg, batch))
    }

    fn from_net(net: Net, cfg: &DynamicsConfig, batch: usize) -> Self {
        let layout = net.layout.clone();
        let (k, ml, o_dim) = (net.members, layout.member_len, layout.out_dim);
        EnsembleTrainer {
            works: (0..k).map(|_| MemberWork::new(&layout, batch)).collect(),
            adams: (0..k).map(|_| Adam::new(cfg.optimizer, ml)).collect(),
            adam_max: Adam::new(cfg.optimizer, o_dim),
            adam_min: Adam::new(cfg.optimizer, o_dim),
            gmax: vec![0.0; o_dim],
            gmin: vec![0.0; o_dim],
            losses: vec![0.0; k],
            decay: cfg
                .hidden_decay
                .iter()
                .copied()
                .chain([cfg.mean_decay, cfg.logvar_decay])
                .collect(),
            reg: cfg.logvar_bound_reg,
            layout,
            net,
        }
    }

    /// Members.
    pub fn members(&self) -> usize {
        self.net.members
    }

    /// One step: member `e` trains on the rows `rows[e][range]` (at most the construction's
    /// `batch`) of `x` `[n, S + A]` (standardised inputs) and `y` `[n, 1 + S]`. Allocates
    /// nothing. Returns each member's loss (NLL + decay) before the step.
    ///
    /// # Panics
    /// If `rows` does not have one list per member, or `range` holds more rows than the buffers.
    pub fn step<R: AsRef<[Index]> + Sync>(
        &mut self,
        x: &[f32],
        y: &[f32],
        rows: &[R],
        range: std::ops::Range<usize>,
    ) -> &[f32] {
        assert_eq!(rows.len(), self.net.members, "one row list per member");
        let b = range.len();
        let (i_dim, o_dim) = (self.layout.in_dim, self.layout.out_dim);
        {
            let Net { params, max_logvar, min_logvar, .. } = &mut self.net;
            let (mx, mn) = (&max_logvar[..], &min_logvar[..]);
            let (lay, dec) = (&self.layout, &self.decay[..]);
            self.works
                .par_iter_mut()
                .zip(params.par_chunks_mut(lay.member_len))
                .zip(self.adams.par_iter_mut())
                .zip(rows.par_iter())
                .zip(self.losses.par_iter_mut())
                .for_each(|((((w, p), adam), ix), loss)| {
                    for (r, &row) in ix.as_ref()[range.clone()].iter().enumerate() {
                        let row = row as usize;
                        w.x[r * i_dim..(r + 1) * i_dim]
                            .copy_from_slice(&x[row * i_dim..(row + 1) * i_dim]);
                        w.y[r * o_dim..(r + 1) * o_dim]
                            .copy_from_slice(&y[row * o_dim..(row + 1) * o_dim]);
                    }
                    w.forward(lay, p, mx, mn, b);
                    *loss = w.loss(lay, mx, mn, b);
                    w.backward(lay, p, dec, b);
                    adam.step(p, &w.grad);
                });
        }
        // Shared bounds: Σ over members in member order (deterministic), + the regulariser.
        self.gmax.fill(self.reg);
        self.gmin.fill(-self.reg);
        for w in &self.works {
            self.gmax.iter_mut().zip(&w.dmax).for_each(|(g, d)| *g += d);
            self.gmin.iter_mut().zip(&w.dmin).for_each(|(g, d)| *g += d);
        }
        self.adam_max.step(&mut self.net.max_logvar, &self.gmax);
        self.adam_min.step(&mut self.net.min_logvar, &self.gmin);
        &self.losses
    }
}

/// `[member]` MSE of `mean` `[K, h, O]` against `y` `[h, O]` (mean over rows and dims, f64 sums).
pub(crate) fn holdout_mse(mean: &[f32], y: &[f32], k: usize, h: usize, o: usize) -> Vec<f32> {
    (0..k)
        .map(|e| {
            let m = &mean[e * h * o..(e + 1) * h * o];
            let s: f64 = m.iter().zip(&y[..h * o]).map(|(p, t)| ((p - t) as f64).powi(2)).sum();
            (s / (h * o) as f64) as f32
        })
        .collect()
}

/// Indices of the `count` smallest values, smallest first (ties: lower index first; NaN last).
pub(crate) fn lowest(values: &[f32], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]).then(a.cmp(&b)));
    order.truncate(count);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowest_picks_the_smallest_in_order() {
        assert_eq!(lowest(&[3.0, 1.0, 2.0, 1.0, 0.5], 3), vec![4, 1, 3]);
    }
}
