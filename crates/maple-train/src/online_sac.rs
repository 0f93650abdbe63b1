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

use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig, SacError, SacMetrics};
use maple_core::Rng;
use maple_env::mujoco::{EvalReport, MujocoConfig, MujocoEnv, MujocoError, VecEnv};
use maple_env::{Env, StepResult};

/// What can stop [`train`] or [`rollout`] before it starts.
#[derive(Debug, thiserror::Error)]
pub enum OnlineSacError {
    /// The environment could not be built.
    #[error(transparent)]
    Env(#[from] MujocoError),
    /// The agent's configuration is invalid.
    #[error(transparent)]
    Sac(#[from] SacError),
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
        }
    }
}

/// One recorded transition stream, row-major columns (the D4RL layout before writing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransitionLog {
    /// `[N, S]`.
    pub observations: Vec<f32>,
    /// `[N, A]`.
    pub actions: Vec<f32>,
    /// `[N]`.
    pub rewards: Vec<f32>,
    /// `[N, S]`.
    pub next_observations: Vec<f32>,
    /// `[N]`: the step ended in a terminal state.
    pub terminals: Vec<bool>,
    /// `[N]`: the episode was cut here (1000-step limit, or the end of the collection).
    pub timeouts: Vec<bool>,
    /// `[N, nq]`: positions at the observation (before the action).
    pub qpos: Vec<f64>,
    /// `[N, nv]`.
    pub qvel: Vec<f64>,
    /// `[N]`: log π(a|s) of the behaviour policy that chose the action.
    pub action_log_probs: Vec<f32>,
}

impl TransitionLog {
    /// Rows.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    fn push(&mut self, obs: &[f32], a: &[f32], logp: f32, s: &StepResult) {
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(a);
        self.rewards.push(s.reward as f32);
        self.next_observations.extend_from_slice(&s.obs);
        self.terminals.push(s.terminated);
        self.timeouts.push(s.truncated);
        self.action_log_probs.push(logp);
    }

    fn push_state(&mut self, env: &MujocoEnv) {
        self.qpos.extend_from_slice(env.qpos());
        self.qvel.extend_from_slice(env.qvel());
    }

    /// Marks the last row as a timeout unless it is terminal, so the final partial episode has
    /// an explicit end.
    pub fn close(&mut self) {
        if let (Some(false), Some(o)) = (self.terminals.last(), self.timeouts.last_mut()) {
            *o = true;
        }
    }

    /// Appends another log (e.g. medium + expert).
    pub fn extend(&mut self, o: &TransitionLog) {
        self.observations.extend_from_slice(&o.observations);
        self.actions.extend_from_slice(&o.actions);
        self.rewards.extend_from_slice(&o.rewards);
        self.next_observations.extend_from_slice(&o.next_observations);
        self.terminals.extend_from_slice(&o.terminals);
        self.timeouts.extend_from_slice(&o.timeouts);
        self.qpos.extend_from_slice(&o.qpos);
        self.qvel.extend_from_slice(&o.qvel);
        self.action_log_probs.extend_from_slice(&o.action_log_probs);
    }

    /// Undiscounted returns of the complete episodes (ended by a terminal or a timeout).
    pub fn episode_returns(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut r = 0.0;
        for i in 0..self.len() {
            r += f64::from(self.rewards[i]);
            if self.terminals[i] || self.timeouts[i] {
                out.push(r);
                r = 0.0;
            }
        }
        out
    }
}

/// What the loop reports to its [`Observer`].
#[derive(Debug)]
pub enum Event<'a> {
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
        /// The agent, for snapshots.
        agent: &'a Sac,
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
    /// `(step, mean, std)` of every evaluation.
    pub curve: Vec<(usize, f64, f64)>,
    /// Every transition collected, in order, when `record` was asked for.
    pub log: Option<TransitionLog>,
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

/// Trains SAC online on `env_cfg`. With `record`, every transition goes into the returned
/// [`TransitionLog`] (the *medium-replay* raw material).
pub fn train(
    env_cfg: &MujocoConfig,
    cfg: &OnlineSacConfig,
    record: bool,
    observer: &mut dyn Observer,
) -> Result<Trained, OnlineSacError> {
    let task = env_cfg.task;
    let (s, a) = (task.obs_dim(), task.act_dim());
    let mut sac_cfg = cfg.sac.clone();
    sac_cfg.obs_dim = s;
    sac_cfg.act_dim = a;
    let root = Rng::new(cfg.seed);
    let mut agent = Sac::new(sac_cfg.clone(), &mut root.fork(0))?;
    let mut rng = root.fork(1);
    let mut env_rng = root.fork(2);
    let eval_root = root.fork(3);
    let mut env = MujocoEnv::new(env_cfg.clone())?;
    let mut venv = VecEnv::new(env_cfg, cfg.eval_envs.max(1))?;
    let mut buf = ReplayBuffer::new(cfg.replay_capacity.min(cfg.total_steps.max(1)), s, a);
    let mut batch = Batch::new(sac_cfg.batch_size, s, a);
    let mut log = record.then(TransitionLog::default);
    let mut curve = Vec::new();
    let mut obs = env.reset(&mut env_rng);
    let mut ep_ret = 0.0;
    let mut metrics: Option<SacMetrics> = None;
    let mut evals = 0u64;
    let mut step = 0;
    while step < cfg.total_steps {
        let (act, logp) = if step < cfg.start_steps {
            ((0..a).map(|_| rng.uniform_range(-1.0, 1.0)).collect(), uniform_log_prob(a))
        } else {
            let (act, lp) = agent.act(&obs, 1, false, &mut rng);
            (act, lp[0])
        };
        if let Some(l) = log.as_mut() {
            l.push_state(&env);
        }
        let r = env.step_raw(&act);
        if let Some(l) = log.as_mut() {
            l.push(&obs, &act, logp, &r);
        }
        buf.push(&obs, &act, r.reward as f32, &r.obs, r.terminated);
        ep_ret += r.reward;
        let done = r.done();
        obs = if done { env.reset(&mut env_rng) } else { r.obs };
        step += 1;
        if step > cfg.start_steps && step % cfg.update_every.max(1) == 0 {
            for _ in 0..cfg.updates_per_step {
                buf.sample(sac_cfg.batch_size, &mut rng, &mut batch);
                metrics = Some(agent.update(&batch, &mut rng));
            }
        }
        let finished = done.then_some(ep_ret);
        if done {
            ep_ret = 0.0;
        }
        let mut stop = observer.on_event(Event::Step {
            step,
            episode_return: finished,
            metrics: metrics.as_ref(),
        }) == Control::Stop;
        if cfg.eval_every > 0 && (step % cfg.eval_every == 0 || step == cfg.total_steps) {
            let report = evaluate(&agent, &mut venv, cfg.eval_episodes, &eval_root.fork(evals));
            evals += 1;
            curve.push((step, report.mean(), report.std()));
            stop |= observer.on_event(Event::Eval { step, report: &report, agent: &agent })
                == Control::Stop;
        }
        if stop {
            break;
        }
    }
    if let Some(l) = log.as_mut() {
        l.close();
    }
    Ok(Trained { agent, steps: step, curve, log })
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
