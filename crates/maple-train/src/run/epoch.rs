//! The epoch loop of Algorithm 1, in the paper's order (`epochs`):
//! 1. [`Algorithm::rollouts`]: model rollouts into the model buffer (none for `sac-offline`);
//! 2. [`Algorithm::updates`]: `updates_per_epoch` updates, the epoch means of their metrics;
//! 3. the **divergence guard** on those means ([`check_updates`]);
//! 4. when due (every `eval_every` epochs and after the last), [`crate::eval::evaluate`] of
//!    [`Algorithm::policy`]: `eval_episodes` deterministic episodes in the run's evaluation
//!    environment (the real task, or the drift probe: [`crate::env`]) (episode
//!    `e` of epoch `k` reset from `Rng::new(seed).fork(6).fork(k).fork(e)`), the D4RL score; a
//!    non-finite return is divergence too;
//! 5. [`Algorithm::end_epoch`] (MAPLE: the env pool's hidden refresh every `refresh_every`
//!    epochs);
//! 6. the record: one `metrics.csv` row ([`crate::run::METRIC_COLUMNS`], the file rewritten
//!    atomically) and `meta.json`;
//! 7. a checkpoint every `checkpoint_every` epochs and after the last, once the agent's
//!    parameters are checked finite; then the [`Observer`], which may ask the run to stop (a
//!    stop writes a checkpoint first).

use std::time::Instant;

use maple_core::Rng;
use maple_data::normalized_score;

use crate::config::Schedule;
use crate::env::EvalEnvs;
use crate::error::RunError;
use crate::run::dir::{self, write_atomic};
use crate::run::dir::{Meta, RunDir, Status, checkpoint_name, save_checkpoint, save_final};
use crate::run::guard::check_updates;
use crate::run::metrics::EpochMetrics;
use crate::run::resolved::ResolvedConfig;
use crate::run::tensorboard::{EVENTS_FILE, events_from_csv};
use crate::run::{Algorithm, Control, Observer, RunOptions, RunOutcome, RunRngs};

/// What the loop carries from epoch to epoch besides the algorithm.
pub(crate) struct Loop<'a> {
    pub(crate) resolved: &'a ResolvedConfig,
    pub(crate) dir: &'a RunDir,
    pub(crate) rngs: &'a mut RunRngs,
    /// `metrics.csv` so far (header included).
    pub(crate) csv: &'a mut String,
    pub(crate) meta: &'a mut Meta,
}

/// The epochs from `start` to the last (see the module docs), then the inference checkpoint.
pub(crate) fn epochs(
    mut l: Loop<'_>,
    algo: &mut dyn Algorithm,
    start: usize,
    observer: &mut dyn Observer,
    opts: &RunOptions,
) -> Result<RunOutcome, RunError> {
    let cfg = &l.resolved.settings.schedule;
    let mut evaluation = Evaluation::new(l.resolved)?;
    let mut out = Vec::new();
    let mut status = Status::Finished;
    for epoch in start..cfg.epochs {
        let m = run_epoch(algo, l.rngs, &mut evaluation, epoch, cfg, opts)?;
        record(&mut l, &m)?;
        let done = epoch + 1;
        let last = done == cfg.epochs;
        if last || (cfg.checkpoint_every > 0 && done.is_multiple_of(cfg.checkpoint_every)) {
            l.meta.last_checkpoint = Some(save_checkpoint(l.dir, algo, done, l.rngs, l.csv)?);
        }
        l.dir.write_meta(l.meta)?;
        let control = observer.on_epoch(&m, cfg.epochs);
        out.push(m);
        if control == Control::Stop && !last {
            stop(&mut l, algo, done)?;
            status = Status::Stopped;
            break;
        }
    }
    // (A resume of a finished run keeps its inference checkpoint and sidecar.)
    let already = out.is_empty() && l.dir.checkpoints().join(dir::AGENT_FILE).is_file();
    if status == Status::Finished && !already {
        save_final(l.resolved, algo, l.dir, out.last())?;
    }
    Ok(RunOutcome {
        epochs: out,
        epochs_done: l.meta.epochs_done,
        status,
        run_dir: l.dir.root.clone(),
        final_params: algo.agent_checkpoint(),
    })
}

/// Steps 1–5 of one epoch (see the module docs): rollouts, updates (checked for divergence),
/// the evaluation when due, the epoch's end; the epoch's metrics with the time of each part.
fn run_epoch(
    algo: &mut dyn Algorithm,
    rngs: &mut RunRngs,
    evaluation: &mut Evaluation,
    epoch: usize,
    cfg: &Schedule,
    opts: &RunOptions,
) -> Result<EpochMetrics, RunError> {
    let t0 = Instant::now();
    let rollout = algo.rollouts(rngs)?;
    let rollout_secs = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut train = algo.updates(cfg.updates_per_epoch, rngs)?;
    if opts.inject_nan_at_epoch == Some(epoch) {
        train.qf1_loss = f64::NAN;
    }
    let update_secs = t1.elapsed().as_secs_f64();
    check_updates(epoch, &train, cfg.q_abs_limit)?;
    let t2 = Instant::now();
    let eval = evaluation.when_due(algo, epoch)?;
    let eval_secs = t2.elapsed().as_secs_f64();
    let refreshed = algo.end_epoch(epoch)?;
    Ok(EpochMetrics {
        epoch,
        updates: algo.updates_done(),
        epoch_secs: t0.elapsed().as_secs_f64(),
        rollout_secs,
        update_secs,
        eval_secs,
        rollout,
        model_pool_rows: algo.model_rows(),
        train,
        eval_return_mean: eval.return_mean,
        eval_return_std: eval.return_std,
        eval_length_mean: eval.length_mean,
        eval_normalized_score: eval.score,
        refreshed,
    })
}

/// Step 6: the epoch's row appended to `metrics.csv` (rewritten atomically, and the
/// TensorBoard events file derived from it: [`crate::run::tensorboard`]) and `meta.json`'s
/// counters.
fn record(l: &mut Loop<'_>, m: &EpochMetrics) -> Result<(), RunError> {
    l.csv.push_str(&m.csv_row());
    l.csv.push('\n');
    write_atomic(&l.dir.root.join(dir::METRICS_FILE), l.csv.as_bytes())?;
    write_atomic(&l.dir.root.join(EVENTS_FILE), &events_from_csv(l.csv))?;
    l.meta.epochs_done = m.epoch + 1;
    l.meta.updates = m.updates;
    Ok(())
}

/// A stop asked for by the observer after `done` epochs: a checkpoint of them unless the
/// schedule just wrote it.
fn stop(l: &mut Loop<'_>, algo: &dyn Algorithm, done: usize) -> Result<(), RunError> {
    let name = format!("{}/{}", dir::CHECKPOINTS_DIR, checkpoint_name(done));
    if l.meta.last_checkpoint.as_deref() != Some(name.as_str()) {
        l.meta.last_checkpoint = Some(save_checkpoint(l.dir, algo, done, l.rngs, l.csv)?);
    }
    Ok(())
}

/// One evaluation's `eval/*` columns (NaN when none was due).
struct EvalRow {
    return_mean: f64,
    return_std: f64,
    length_mean: f64,
    score: f64,
}

/// Step 4: the evaluation environments, the evaluation stream and the task's D4RL scores.
struct Evaluation {
    venv: Option<Box<dyn EvalEnvs>>,
    rng: Rng,
    episodes: usize,
    max_steps: usize,
    every: usize,
    epochs: usize,
    ref_scores: (f64, f64),
}

impl Evaluation {
    fn new(resolved: &ResolvedConfig) -> Result<Self, RunError> {
        let s = &resolved.settings.schedule;
        let venv = if s.eval_episodes > 0 {
            let e = resolved.env.capped(s.eval_max_steps);
            Some(e.build(s.eval_episodes.min(10))?)
        } else {
            None
        };
        Ok(Evaluation {
            venv,
            rng: Rng::new(s.seed).fork(6),
            episodes: s.eval_episodes,
            max_steps: s.eval_max_steps,
            every: s.eval_every,
            epochs: s.epochs,
            ref_scores: resolved.task.d4rl_ref_scores(),
        })
    }

    /// The evaluation of `algo`'s policy after `epoch`, if one is due.
    fn when_due(&mut self, algo: &dyn Algorithm, epoch: usize) -> Result<EvalRow, RunError> {
        let nan = EvalRow {
            return_mean: f64::NAN,
            return_std: f64::NAN,
            length_mean: f64::NAN,
            score: f64::NAN,
        };
        let due = (epoch + 1).is_multiple_of(self.every) || epoch + 1 == self.epochs;
        let Some(venv) = self.venv.as_mut().filter(|_| due) else {
            return Ok(nan);
        };
        let rng = self.rng.fork(epoch as u64);
        let e = crate::eval::evaluate(
            algo.policy(),
            venv.as_mut(),
            self.episodes,
            self.max_steps,
            &rng,
        )?;
        let n = e.returns.len() as f64;
        let mean = e.returns.iter().sum::<f64>() / n;
        let std = (e.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        if !mean.is_finite() {
            return Err(RunError::Diverged {
                epoch,
                metric: "eval/return_mean".into(),
                value: mean,
                why: "not finite".into(),
            });
        }
        Ok(EvalRow {
            return_mean: mean,
            return_std: std,
            length_mean: e.lengths.iter().sum::<usize>() as f64 / n,
            score: normalized_score(mean, self.ref_scores.0, self.ref_scores.1),
        })
    }
}
