//! Online SAC on a MuJoCo task — the behaviour-policy trainer behind `maple collect` — and
//! policy rollouts that record every transition with the D4RL side information (qpos, qvel,
//! behaviour log-probabilities, timeouts).
//!
//! The loop follows CleanRL's `sac_continuous_action.py`: `start_steps` uniformly random actions,
//! then actions sampled from the policy; after each environment step (from `start_steps` on)
//! `updates_per_step` SAC updates on minibatches drawn uniformly from the replay buffer; the
//! Bellman target bootstraps through time-limit truncations (only `terminated` stops it). Every
//! `eval_every` steps the deterministic policy `tanh(μ)` is evaluated on `eval_episodes` fresh
//! episodes in parallel ([`maple_env::mujoco::VecEnv`]). The caller sees progress, evaluations and
//! policy snapshots through an [`Observer`], which is how `maple collect` saves the *medium*
//! policy (the first evaluation at or above a target return) and stops *medium-replay* recording.
//!
//! Randomness: the run seed gives the network initialisation (`fork(0)`), the exploration and
//! update noise (`fork(1)`), the training environment's resets (`fork(2)`) and each evaluation's
//! episodes (`fork(3).fork(eval index)`), so a seed fixes the whole run for a thread count.

mod log;
mod session;
mod state;

use std::path::PathBuf;

use maple_agents::sac::{ReplayBuffer, Sac, SacConfig, SacError, SacMetrics};
use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use maple_data::PoolError;
use maple_env::Env;
use maple_env::mujoco::{EvalReport, MujocoConfig, MujocoEnv, MujocoError, VecEnv};
use maple_nn::Checkpoint;

pub use log::TransitionLog;
use session::Session;
use state::Resumed;

/// What can stop [`train`] or [`rollout`].
#[derive(Debug, thiserror::Error)]
pub enum OnlineSacError {
    /// The environment could not be built.
    #[error(transparent)]
    Env(#[from] MujocoError),
    /// The agent's configuration is invalid, or its part of a checkpoint cannot be read.
    #[error(transparent)]
    Sac(#[from] SacError),
    /// A checkpoint file is damaged, of another kind, or does not fit.
    #[error("online SAC checkpoint: {0}")]
    State(#[from] TensorFileError),
    /// The replay buffer of a checkpoint cannot be written or read.
    #[error("online SAC checkpoint: {0}")]
    Replay(#[from] PoolError),
    /// A checkpoint folder cannot be created, renamed or removed.
    #[error("online SAC checkpoint {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The checkpoint folder holds another run (different settings); nothing was changed.
    #[error(
        "{dir} holds the checkpoint of a different training run ({what} differs); \
         use another output path or remove that folder"
    )]
    Mismatch {
        /// The checkpoint folder.
        dir: PathBuf,
        /// Which part of the run's identity differs.
        what: &'static str,
    },
}

/// How to train.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OnlineSacConfig {
    /// The agent; `obs_dim` / `act_dim` are overwritten from the task.
    pub sac: SacConfig,
    /// Environment steps in total.
    pub total_steps: usize,
    /// Initial steps with uniformly random actions and no updates (CleanRL `learning_starts`
    /// 5e3; rlkit / SB3 examples 1e4). Default 10,000.
    pub start_steps: usize,
    /// SAC updates per update round after `start_steps`. Default 1.
    pub updates_per_step: usize,
    /// Environment steps between update rounds (1 = after every step, the reference; larger
    /// values trade sample efficiency for speed). Default 1.
    pub update_every: usize,
    /// Replay capacity in transitions. Default 1,000,000.
    pub replay_capacity: usize,
    /// Evaluate every this many environment steps (0 = never). Default 5,000.
    pub eval_every: usize,
    /// Deterministic evaluation episodes per evaluation. Default 10.
    pub eval_episodes: usize,
    /// Parallel evaluation environments. Default 10.
    pub eval_envs: usize,
    /// Run seed.
    pub seed: u64,
    /// The first evaluation whose mean return reaches this is kept as the *medium* snapshot
    /// (`None`: none is kept). Default `None`.
    #[serde(default)]
    pub medium_return: Option<f64>,
}

impl OnlineSacConfig {
    /// Reference defaults for `total_steps` steps.
    pub fn new(total_steps: usize, seed: u64) -> Self {
        OnlineSacConfig {
            sac: SacConfig::new(1, 1),
            total_steps,
            start_steps: 10_000,
            updates_per_step: 1,
            update_every: 1,
            replay_capacity: 1_000_000,
            eval_every: 5_000,
            eval_episodes: 10,
            eval_envs: 10,
            seed,
            medium_return: None,
        }
    }
}

/// One deterministic evaluation during training (a row of `maple collect`'s `curve.csv`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalRecord {
    /// Environment steps so far.
    pub step: usize,
    /// Wall-clock seconds of training so far, summed over resumed processes.
    pub wall_s: f64,
    /// Mean evaluation return.
    pub mean: f64,
    /// Standard deviation of the evaluation returns.
    pub std: f64,
    /// The temperature after the last update (0 before any).
    pub alpha: f32,
    /// The last update's first critic loss.
    pub qf1_loss: f32,
    /// The last update's actor loss.
    pub actor_loss: f32,
    /// Return of the last finished training episode (NaN before the first).
    pub train_return: f64,
}

/// A policy kept from an evaluation: the agent as [`Sac::checkpoint`] at that step.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Environment steps when it was taken.
    pub step: usize,
    /// Its evaluation's mean return.
    pub mean: f64,
    /// The actor, critics and temperature.
    pub checkpoint: Checkpoint,
}

impl Snapshot {
    fn of(agent: &Sac, step: usize, mean: f64) -> Self {
        Snapshot { step, mean, checkpoint: agent.checkpoint() }
    }

    /// The agent (fresh optimiser state).
    pub fn agent(&self) -> Result<Sac, SacError> {
        Sac::from_checkpoint(&self.checkpoint, std::path::Path::new("<snapshot>"))
    }
}

/// Where and how often [`train`] saves its whole state, so that a killed run started again with
/// the same settings continues to the same bits as an uninterrupted one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Checkpointing {
    /// The checkpoint folder (its `state/` holds the newest checkpoint).
    pub dir: PathBuf,
    /// Save at the first episode end at or after every multiple of this many steps.
    pub every: usize,
}

/// What the loop reports to its [`Observer`].
#[derive(Debug)]
pub enum Event<'a> {
    /// Once, before the first step, when training continues from a checkpoint.
    Resumed {
        /// Environment steps already taken.
        step: usize,
    },
    /// After every environment step.
    Step {
        /// Environment steps so far.
        step: usize,
        /// Return of the episode that just ended, if one did.
        episode_return: Option<f64>,
        /// The last update's metrics (None before `start_steps`).
        metrics: Option<&'a SacMetrics>,
    },
    /// After an evaluation.
    Eval {
        /// Environment steps so far.
        step: usize,
        /// The evaluation's returns.
        report: &'a EvalReport,
        /// Every evaluation so far, this one last.
        curve: &'a [EvalRecord],
        /// This evaluation made the medium snapshot.
        new_medium: bool,
        /// The agent, for snapshots.
        agent: &'a Sac,
        /// The stream recorded so far, when recording.
        log: Option<&'a TransitionLog>,
    },
    /// After a checkpoint was written.
    Checkpoint {
        /// Environment steps saved.
        step: usize,
    },
}

/// Receives [`Event`]s; returning [`Control::Stop`] ends training after this event.
pub trait Observer {
    /// Handles one event.
    fn on_event(&mut self, event: Event<'_>) -> Control;
}

/// Whether to continue.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Keep going.
    Continue,
    /// Stop training now.
    Stop,
}

impl<F: FnMut(Event<'_>) -> Control> Observer for F {
    fn on_event(&mut self, event: Event<'_>) -> Control {
        self(event)
    }
}

/// The outcome of [`train`].
pub struct Trained {
    /// The final agent.
    pub agent: Sac,
    /// Environment steps actually taken.
    pub steps: usize,
    /// Every evaluation.
    pub curve: Vec<EvalRecord>,
    /// Every transition collected, in order, when `record` was asked for.
    pub log: Option<TransitionLog>,
    /// The first evaluation at or above [`OnlineSacConfig::medium_return`].
    pub medium: Option<Snapshot>,
    /// The evaluation with the highest mean return (the first of equals).
    pub best: Option<Snapshot>,
    /// The step this process started from, when it continued a checkpoint.
    pub resumed_at: Option<usize>,
}

/// The uniform density's log on `[−1, 1]^A`: `−A ln 2`.
pub fn uniform_log_prob(act_dim: usize) -> f32 {
    -(act_dim as f32) * std::f32::consts::LN_2
}

/// Deterministic evaluation of `agent` on `episodes` episodes.
pub fn evaluate(agent: &Sac, venv: &mut VecEnv, episodes: usize, rng: &Rng) -> EvalReport {
    let mut noise = Rng::new(0); // unused: deterministic actions draw nothing
    venv.evaluate(episodes, rng, |obs, n| agent.act(obs, n, true, &mut noise).0)
}

/// The loop's running totals: with the agent, the replay buffer, the log and the generators,
/// everything a checkpoint holds.
#[derive(Clone, Debug, Default)]
pub(crate) struct Progress {
    pub(crate) step: usize,
    pub(crate) evals: u64,
    pub(crate) train_return: f64,
    pub(crate) metrics: Option<SacMetrics>,
    pub(crate) curve: Vec<EvalRecord>,
    pub(crate) medium: Option<Snapshot>,
    pub(crate) best: Option<Snapshot>,
    /// Wall-clock seconds spent by earlier processes.
    pub(crate) wall_s: f64,
}

/// Trains SAC online on `env_cfg`. With `record`, every transition goes into the returned
/// [`TransitionLog`] (the *medium-replay* raw material). With `checkpointing`, the whole state
/// is saved at the first episode end after every `every` steps and when training completes; a
/// call with the same settings and folder continues from the newest checkpoint (or returns the
/// completed run at once) and gives the same result, bit for bit, as an uninterrupted run. A
/// folder holding another run's checkpoint is refused before anything is trained.
pub fn train(
    env_cfg: &MujocoConfig,
    cfg: &OnlineSacConfig,
    record: bool,
    checkpointing: Option<&Checkpointing>,
    observer: &mut dyn Observer,
) -> Result<Trained, OnlineSacError> {
    let task = env_cfg.task;
    let mut sac_cfg = cfg.sac.clone();
    sac_cfg.obs_dim = task.obs_dim();
    sac_cfg.act_dim = task.act_dim();
    let root = Rng::new(cfg.seed);
    let identity = state::Identity::new(env_cfg, cfg, record);
    let resumed = match checkpointing {
        Some(c) => state::load(&c.dir, &identity, task)?,
        None => None,
    };
    let resumed_at = resumed.as_ref().map(|r| r.progress.step);
    let run = match resumed {
        Some(r) => r,
        None => fresh_start(&sac_cfg, cfg, record, &root)?,
    };
    let eval_root = root.fork(3);
    if run.complete {
        return Ok(finish(run.agent, run.log, run.progress, resumed_at));
    }
    if let Some(step) = resumed_at {
        observer.on_event(Event::Resumed { step });
    }
    let saving = checkpointing.map(|c| session::Saving { checkpointing: c, identity: &identity });
    let mut session = Session::open(run, env_cfg, cfg)?;
    let stopped = session.run(&eval_root, saving.as_ref(), observer)?;
    session.close(saving.as_ref(), stopped, observer, resumed_at)
}

/// A run's state before its first step: the network initialised from `root.fork(0)`, the
/// exploration and update noise `root.fork(1)`, the resets `root.fork(2)`.
fn fresh_start(
    sac_cfg: &SacConfig,
    cfg: &OnlineSacConfig,
    record: bool,
    root: &Rng,
) -> Result<Resumed, OnlineSacError> {
    let (s, a) = (sac_cfg.obs_dim, sac_cfg.act_dim);
    Ok(Resumed {
        agent: Sac::new(sac_cfg.clone(), &mut root.fork(0))?,
        buf: ReplayBuffer::new(cfg.replay_capacity.min(cfg.total_steps.max(1)), s, a),
        log: record.then(TransitionLog::default),
        rng: root.fork(1),
        env_rng: root.fork(2),
        progress: Progress { train_return: f64::NAN, ..Progress::default() },
        complete: false,
    })
}

impl Progress {
    /// Appends an evaluation to the curve and updates the medium and best snapshots; returns
    /// whether it made the medium one.
    fn record_eval(
        &mut self,
        agent: &Sac,
        report: &EvalReport,
        wall_s: f64,
        medium_return: Option<f64>,
    ) -> bool {
        let (step, mean) = (self.step, report.mean());
        let m = self.metrics.unwrap_or_default();
        self.curve.push(EvalRecord {
            step,
            wall_s,
            mean,
            std: report.std(),
            alpha: m.alpha,
            qf1_loss: m.qf1_loss,
            actor_loss: m.actor_loss,
            train_return: self.train_return,
        });
        let new_medium = self.medium.is_none() && medium_return.is_some_and(|t| mean >= t);
        if new_medium {
            self.medium = Some(Snapshot::of(agent, step, mean));
        }
        if self.best.as_ref().is_none_or(|b| mean > b.mean) {
            self.best = Some(Snapshot::of(agent, step, mean));
        }
        new_medium
    }
}

fn finish(
    agent: Sac,
    mut log: Option<TransitionLog>,
    progress: Progress,
    resumed_at: Option<usize>,
) -> Trained {
    if let Some(l) = log.as_mut() {
        l.close();
    }
    Trained {
        agent,
        steps: progress.step,
        curve: progress.curve,
        log,
        medium: progress.medium,
        best: progress.best,
        resumed_at,
    }
}

/// Which actions a rollout takes.
pub enum RolloutPolicy<'a> {
    /// Samples from the agent's tanh-Gaussian (D4RL's behaviour data are sampled, not `tanh(μ)`).
    Sample(&'a Sac),
    /// Uniform random actions in `[−1, 1]^A`.
    Uniform,
}

/// Collects exactly `steps` transitions with `policy`, resetting at episode ends (the last
/// partial episode gets a timeout on its final row). Deterministic for `rng`.
pub fn rollout(
    env_cfg: &MujocoConfig,
    policy: RolloutPolicy<'_>,
    steps: usize,
    rng: &mut Rng,
) -> Result<TransitionLog, MujocoError> {
    let mut env = MujocoEnv::new(env_cfg.clone())?;
    let a = env_cfg.task.act_dim();
    let mut env_rng = rng.fork(0xE);
    let mut log = TransitionLog::default();
    let mut obs = env.reset(&mut env_rng);
    for _ in 0..steps {
        let (act, logp) = match &policy {
            RolloutPolicy::Sample(agent) => {
                let (act, lp) = agent.act(&obs, 1, false, rng);
                (act, lp[0])
            }
            RolloutPolicy::Uniform => {
                ((0..a).map(|_| rng.uniform_range(-1.0, 1.0)).collect(), uniform_log_prob(a))
            }
        };
        log.push_state(&env);
        let r = env.step_raw(&act);
        log.push(&obs, &act, logp, &r);
        obs = if r.done() { env.reset(&mut env_rng) } else { r.obs };
    }
    log.close();
    Ok(log)
}
