//! Fitting, in the order of the reference (`bnn.py::train` in MOPO/MAPLE): the data and its
//! holdout split ([`crate::data`]), the fresh or resumed loop state ([`crate::state`],
//! [`crate::resume`]), then epochs of bootstrap minibatches trained member-parallel
//! ([`crate::trainer`]), each followed by the holdout MSE, the best snapshots and the stopping
//! rules; at the end the best snapshots restored and the elites chosen.

use std::path::Path;
use std::time::Instant;

use maple_core::Rng;
use rayon::prelude::*;

use crate::config::DynamicsConfig;
use crate::data::{Split, TrainingData};
use crate::ensemble::Ensemble;
use crate::error::{DynamicsError, Result};
use crate::report::{FitReport, StopReason};
use crate::resume::{self, Identity};
use crate::state::LoopState;
use crate::trainer::{holdout_mse, lowest};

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
    let root = Rng::new(cfg.seed);
    let split = Split::new(data, cfg, &root)?;
    let mut st = LoopState::fresh(data, cfg, &split, &root)?;
    let identity = state_dir.map(|_| Identity::new(cfg, data));
    let resumed = match (state_dir, &identity) {
        (Some(dir), Some(id)) => resume_newest(dir, id, cfg, &mut st)?,
        _ => None,
    };
    observer.on_start(&FitStart::of(&split, cfg));
    // A resumed fit first asks what the uninterrupted fit asked after that epoch (the wall-time
    // cap aside: it counts this call only).
    let mut stop = None;
    if let Some(done) = resumed {
        observer.on_resume(done);
        stop = stopping_rule(cfg, st.epochs_since_update, done);
    }
    let checkpoint = match (state_dir, &identity) {
        (Some(dir), Some(id)) if every > 0 => Some((dir, id)),
        _ => None,
    };
    let wall_before = st.wall_secs;
    let mut holdout = Holdout::new(cfg.members, &split);
    let stop = loop {
        if let Some(stop) = stop {
            break stop;
        }
        let interrupted = train_epoch(&mut st, &split, cfg, observer, &mut holdout)?;
        stop = if interrupted {
            Some(StopReason::Interrupted)
        } else {
            stopping_rule(cfg, st.epochs_since_update, st.epoch).or_else(|| {
                let over = cfg.max_wall_secs.is_some_and(|t| start.elapsed().as_secs_f64() > t);
                over.then_some(StopReason::WallTime)
            })
        };
        // The state after a complete epoch: every `every` epochs and after the last one.
        if let Some((dir, id)) = checkpoint
            && !interrupted
            && (st.epoch.is_multiple_of(every) || stop.is_some())
        {
            st.wall_secs = wall_before + start.elapsed().as_secs_f64();
            resume::save(dir, id, &st)?;
        }
    };
    let wall_secs = wall_before + start.elapsed().as_secs_f64();
    Ok(finish(st, data, cfg, split, &mut holdout, stop, wall_secs))
}

impl FitStart {
    /// The start of a fit on `split` with `cfg`.
    fn of(split: &Split, cfg: &DynamicsConfig) -> FitStart {
        FitStart {
            train_rows: split.n_train,
            holdout_rows: split.hold.len(),
            steps_per_epoch: split.n_train.div_ceil(cfg.batch_size.min(split.n_train)),
            max_epochs: cfg.max_epochs,
        }
    }
}

/// The stopping rules checked after an epoch (the interrupt and the wall-time cap aside):
/// early stopping once no member improved for more than `patience` epochs, then the epoch cap
/// with `epochs` done.
fn stopping_rule(
    cfg: &DynamicsConfig,
    epochs_since_update: usize,
    epochs: usize,
) -> Option<StopReason> {
    if epochs_since_update > cfg.patience {
        Some(StopReason::EarlyStopped)
    } else if cfg.max_epochs.is_some_and(|m| epochs >= m) {
        Some(StopReason::MaxEpochs)
    } else {
        None
    }
}

/// Loads the newest complete state under `dir` into `st`, if there is one; returns the epochs
/// it has done. A state past `cfg.max_epochs` is refused.
fn resume_newest(
    dir: &Path,
    id: &Identity,
    cfg: &DynamicsConfig,
    st: &mut LoopState,
) -> Result<Option<usize>> {
    let Some((_, path)) = resume::newest(dir) else { return Ok(None) };
    let done = resume::load(&path, id, st)?;
    if let Some(m) = cfg.max_epochs.filter(|&m| done > m) {
        return Err(DynamicsError::StateMismatch {
            path,
            differs: format!("the state has {done} epochs done, past max_epochs {m} of this fit"),
        });
    }
    Ok(Some(done))
}

/// Buffers of the holdout evaluation and the epoch's loss sums.
struct Holdout {
    mean: Vec<f32>,
    logvar: Vec<f32>,
    loss_sum: Vec<f64>,
}

impl Holdout {
    fn new(members: usize, split: &Split) -> Self {
        let n = members * split.y_hold.len();
        Holdout { mean: vec![0.0; n], logvar: vec![0.0; n], loss_sum: vec![0.0; members] }
    }

    /// `[member]` holdout MSE of `st`'s current weights (fast inference path, mean only).
    fn mse(&mut self, st: &LoopState, split: &Split) -> Vec<f32> {
        let (k, h) = (st.trainer.net.members, split.hold.len());
        let o_dim = st.trainer.layout.out_dim;
        st.trainer.net.infer_normalized(&split.x_hold, h, &mut self.mean, &mut self.logvar);
        holdout_mse(&self.mean, &split.y_hold, k, h, o_dim)
    }
}

/// One epoch: every member's bootstrap sample shuffled, its minibatches trained, then the
/// holdout MSE, the best snapshots kept and the epoch logged. Returns whether the observer
/// stopped it mid-epoch.
fn train_epoch(
    st: &mut LoopState,
    split: &Split,
    cfg: &DynamicsConfig,
    observer: &mut dyn FitObserver,
    holdout: &mut Holdout,
) -> Result<bool> {
    let t_epoch = Instant::now();
    let (n_train, epoch) = (split.n_train, st.epoch);
    let batch = cfg.batch_size.min(n_train);
    st.idx.par_iter_mut().zip(st.rngs.par_iter_mut()).for_each(|(ix, r)| r.shuffle(ix));
    holdout.loss_sum.fill(0.0);
    let mut steps_done = 0usize;
    let mut interrupted = false;
    for step in 0..n_train.div_ceil(batch) {
        let pos = step * batch;
        let b = batch.min(n_train - pos);
        let losses = st.trainer.step(&split.x_train, &split.y_train, &st.idx, pos..pos + b);
        for (e, &l) in losses.iter().enumerate() {
            if !l.is_finite() {
                return Err(DynamicsError::Diverged { epoch, step, member: e, loss: l });
            }
            holdout.loss_sum[e] += l as f64;
        }
        steps_done += 1;
        st.report.steps += 1;
        if !observer.on_step(epoch, step) {
            interrupted = true;
            break;
        }
    }
    let mse = holdout.mse(st, split);
    if let Some((e, &l)) = mse.iter().enumerate().find(|(_, l)| !l.is_finite()) {
        return Err(DynamicsError::Diverged { epoch, step: steps_done, member: e, loss: l });
    }
    let improved = st.keep_best(&mse, cfg.improvement_threshold);
    let train_loss: Vec<f32> =
        holdout.loss_sum.iter().map(|&s| (s / steps_done.max(1) as f64) as f32).collect();
    let secs = t_epoch.elapsed().as_secs_f64();
    observer.on_epoch(&EpochLog {
        epoch,
        train_loss: train_loss.clone(),
        holdout_mse: mse.clone(),
        improved,
        epochs_since_update: st.epochs_since_update,
        secs,
    });
    st.report.train_loss.push(train_loss);
    st.report.holdout_mse.push(mse);
    st.report.epoch_secs.push(secs);
    st.epoch += 1;
    st.report.epochs = st.epoch;
    Ok(interrupted)
}

/// Every member's best snapshot restored, the elites chosen on the holdout, the report
/// completed.
fn finish(
    st: LoopState,
    data: &TrainingData,
    cfg: &DynamicsConfig,
    split: Split,
    holdout: &mut Holdout,
    stop: StopReason,
    wall_secs: f64,
) -> (Ensemble, FitReport) {
    let LoopState { mut trainer, snapshot, best_epoch, mut report, .. } = st;
    trainer.net.params.copy_from_slice(&snapshot);
    let (k, h, o_dim) = (trainer.net.members, split.hold.len(), trainer.layout.out_dim);
    trainer.net.infer_normalized(&split.x_hold, h, &mut holdout.mean, &mut holdout.logvar);
    let final_mse = holdout_mse(&holdout.mean, &split.y_hold, k, h, o_dim);
    let elites = lowest(&final_mse, cfg.elites);
    report.stop = stop;
    report.best_epoch = best_epoch;
    report.final_holdout_mse = final_mse;
    report.elites = elites.clone();
    report.wall_secs = wall_secs;
    let (s, a) = (data.obs_dim, data.act_dim);
    let ensemble = Ensemble::from_parts(cfg.clone(), s, a, trainer.net, split.scaler, elites);
    (ensemble, report)
}
