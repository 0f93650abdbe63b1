//! Evaluation of a trained policy in the real task (docs/REFERENCES.md R2.8) — MuJoCo, or the
//! [`maple_env::probe::Drift`] probe of the task's shape where no simulator is wanted
//! ([`crate::env`]) — for every algorithm's agent: MAPLE's [`ContextSac`] and the
//! plain [`Sac`] of MOPO, MOPO-loose and offline SAC, behind one [`Policy`] enum.
//!
//! Protocol: deterministic actions `tanh(μ)`; for the recurrent policy, the GRU state and the
//! previous action are zero at every episode start and carried step to step within it; episode
//! `e` resets from `rng.fork(e)`; up to `envs` episodes run at once in parallel environments
//! ([`EvalEnvs`]), so the returns depend neither on the number of environments nor on the thread
//! count; an episode ends at a termination, at the environment's time limit or at `max_steps`.
//! The score is D4RL's normalisation of the mean return (`maple_data::normalized_score` with the
//! task's reference scores). [`EvalSettings::perturbation`] scales gravity, friction and body
//! masses of the simulated model ([`Perturbation`]) for robustness checks.
//!
//! A run directory's agent is read by [`crate::run::RunInfo`] and evaluated by
//! [`crate::run::evaluate_run`].

use maple_core::stats::mean_std;
use std::path::{Path, PathBuf};

use maple_agents::MemorylessPolicy;
use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_agents::iql::Iql;
use maple_agents::sac::Sac;
use maple_agents::td3bc::Td3Bc;
use maple_core::Rng;
use maple_data::normalized_score;
use maple_env::{EnvError, Perturbation, StepResult, Task};
use serde::{Deserialize, Serialize};

use crate::config::{AgentKind, Algo};
use crate::env::{EnvBuildError, EnvConfig, EvalEnvs};

/// What can go wrong evaluating a policy or reading a run directory.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The directory is not a (finished) run directory.
    #[error("{path} is not a run directory: {why}")]
    NotARun {
        /// The directory.
        path: PathBuf,
        /// What is missing.
        why: String,
    },
    /// `config.toml` cannot be parsed or lacks a field the evaluation needs.
    #[error("{path}: {why}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The checkpoint is missing or cannot be loaded.
    #[error("checkpoint {path}: {why}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// Why it cannot be used.
        why: String,
    },
    /// An evaluation setting is out of range.
    #[error("invalid evaluation setting {field} = {value}: {why}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
    /// The policy's dimensions do not fit the environment.
    #[error("the policy has S = {obs}, A = {act}; {env} needs S = {need_obs}, A = {need_act}")]
    Mismatch {
        /// The environment (the task's name, or the probe's).
        env: String,
        /// The policy's observation dim.
        obs: usize,
        /// The policy's action dim.
        act: usize,
        /// The task's observation dim.
        need_obs: usize,
        /// The task's action dim.
        need_act: usize,
    },
    /// The environment could not be built (no MuJoCo in this build, missing assets, bad
    /// perturbation).
    #[error(transparent)]
    Build(#[from] EnvBuildError),
    /// The environment refused a step.
    #[error(transparent)]
    Step(#[from] EnvError),
    /// A result file could not be written.
    #[error("writing {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// A policy to evaluate, borrowed: the recurrent context policy or a memoryless one.
#[derive(Clone, Copy, Debug)]
pub enum Policy<'a> {
    /// MAPLE's context-aware SAC (policy GRU over `(s_t, a_{t−1})`).
    Context(&'a ContextSac),
    /// A policy of the current observation (SAC: MOPO, MOPO-loose, offline SAC, CQL, COMBO,
    /// MOBILE; TD3+BC; IQL).
    Plain(&'a dyn MemorylessPolicy),
}

impl<'a> From<&'a ContextSac> for Policy<'a> {
    fn from(a: &'a ContextSac) -> Self {
        Policy::Context(a)
    }
}

impl<'a> From<&'a Sac> for Policy<'a> {
    fn from(a: &'a Sac) -> Self {
        Policy::Plain(a)
    }
}

impl<'a> From<&'a dyn MemorylessPolicy> for Policy<'a> {
    fn from(a: &'a dyn MemorylessPolicy) -> Self {
        Policy::Plain(a)
    }
}

impl Policy<'_> {
    /// `(S, A)` of the policy.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            Policy::Context(p) => (p.config().obs_dim, p.config().act_dim),
            Policy::Plain(p) => (p.obs_dim(), p.act_dim()),
        }
    }

    /// Width of the recurrent state (0 for a memoryless policy).
    pub fn hidden_dim(&self) -> usize {
        match self {
            Policy::Context(p) => p.config().rnn_hidden,
            Policy::Plain(_) => 0,
        }
    }
}

/// A loaded agent of either kind, owned.
#[derive(Debug)]
pub enum Agent {
    /// MAPLE's context-aware SAC.
    Context(Box<ContextSac>),
    /// A memoryless policy (SAC, TD3+BC, IQL).
    Plain(Box<dyn MemorylessPolicy>),
}

impl Agent {
    /// The borrowed [`Policy`].
    pub fn policy(&self) -> Policy<'_> {
        match self {
            Agent::Context(a) => Policy::Context(a),
            Agent::Plain(a) => Policy::Plain(a.as_ref()),
        }
    }

    /// Updates the agent was trained for.
    pub fn updates(&self) -> u64 {
        match self {
            Agent::Context(a) => a.updates(),
            Agent::Plain(a) => a.updates(),
        }
    }

    /// Loads `path` as the agent `algo` trains ([`Algo::agent`]: [`ContextSac`], [`Sac`],
    /// [`Td3Bc`], [`Iql`]).
    pub fn load(algo: Algo, path: &Path) -> Result<Agent, EvalError> {
        let bad = |why: String| EvalError::Checkpoint { path: path.to_path_buf(), why };
        if !path.is_file() {
            return Err(bad("not found (the run has not finished, or was moved)".into()));
        }
        fn plain<A: MemorylessPolicy + 'static, E: ToString>(
            r: Result<A, E>,
        ) -> Result<Agent, String> {
            r.map(|a| Agent::Plain(Box::new(a))).map_err(|e| e.to_string())
        }
        match algo.agent() {
            AgentKind::Context => ContextSac::load(path)
                .map(|a| Agent::Context(Box::new(a)))
                .map_err(|e| e.to_string()),
            AgentKind::Sac => plain(Sac::load(path)),
            AgentKind::Td3Bc => plain(Td3Bc::load(path)),
            AgentKind::Iql => plain(Iql::load(path)),
        }
        .map_err(bad)
    }
}

/// Returns and lengths of evaluation episodes, in episode order.
#[derive(Clone, Debug, PartialEq)]
pub struct Episodes {
    /// Undiscounted return per episode.
    pub returns: Vec<f64>,
    /// Steps per episode.
    pub lengths: Vec<usize>,
}

/// A policy with its acting buffers: the live episodes' inputs gathered in row order, the
/// actions and next hidden states they give.
struct Actor<'a> {
    kind: ActorKind<'a>,
    /// Deterministic acting draws nothing; the generator is only a parameter.
    noise: Rng,
    obs: Vec<f32>,
    last_action: Vec<f32>,
    last_reward: Vec<f32>,
    hidden: Vec<f32>,
    /// `[k_max, A]`.
    action: Vec<f32>,
    /// `[k_max, D]`.
    new_hidden: Vec<f32>,
}

/// The two kinds of agent, the context one with its scratch.
enum ActorKind<'a> {
    Context(&'a ContextSac, Box<ContextActScratch>),
    Plain(&'a dyn MemorylessPolicy),
}

impl<'a> Actor<'a> {
    fn new(policy: Policy<'a>, k_max: usize) -> Self {
        let ((_, a), d) = (policy.dims(), policy.hidden_dim());
        let kind = match policy {
            Policy::Context(p) => ActorKind::Context(p, Box::new(p.act_scratch(k_max))),
            Policy::Plain(p) => ActorKind::Plain(p),
        };
        Actor {
            kind,
            noise: Rng::new(0),
            obs: Vec::new(),
            last_action: Vec::new(),
            last_reward: Vec::new(),
            hidden: Vec::new(),
            action: vec![0.0; k_max * a],
            new_hidden: vec![0.0; k_max * d],
        }
    }

    /// The deterministic actions `[live, A]` of the wave's live episodes (and, for the context
    /// agent, their next hidden states).
    fn act(&mut self, wave: &Wave) -> &[f32] {
        let (m, a, d) = (wave.live.len(), wave.a, wave.d);
        self.obs.clear();
        for &i in &wave.live {
            self.obs.extend_from_slice(&wave.obs[i]);
        }
        match &mut self.kind {
            ActorKind::Context(p, sc) => {
                self.last_action.clear();
                self.hidden.clear();
                self.last_reward.clear();
                for &i in &wave.live {
                    self.last_action.extend_from_slice(&wave.last_action[i * a..(i + 1) * a]);
                    self.hidden.extend_from_slice(&wave.hidden[i * d..(i + 1) * d]);
                    self.last_reward.push(wave.last_reward[i]);
                }
                p.act_into(
                    &self.obs,
                    &self.last_action,
                    &self.last_reward,
                    &self.hidden,
                    m,
                    true,
                    &mut self.noise,
                    sc,
                    &mut self.action[..m * a],
                    &mut self.new_hidden[..m * d],
                );
            }
            ActorKind::Plain(p) => {
                let out = p.act(&self.obs, m, true, &mut self.noise);
                self.action[..m * a].copy_from_slice(&out);
            }
        }
        &self.action[..m * a]
    }
}

/// Up to `venv.len()` episodes run side by side: episodes `first..first + k`.
struct Wave {
    first: usize,
    a: usize,
    d: usize,
    obs: Vec<Vec<f32>>,
    /// Per-episode state: previous action, previous reward and hidden state start at zero.
    last_action: Vec<f32>,
    last_reward: Vec<f32>,
    hidden: Vec<f32>,
    /// The episodes still running, in order.
    live: Vec<usize>,
}

impl Wave {
    /// Resets environment `i` from `rng.fork(first + i)` for each of the `k` episodes.
    fn reset(
        venv: &mut dyn EvalEnvs,
        first: usize,
        k: usize,
        (a, d): (usize, usize),
        rng: &Rng,
    ) -> Wave {
        let mut obs: Vec<Vec<f32>> = Vec::with_capacity(k);
        for i in 0..k {
            obs.push(venv.reset(i, &mut rng.fork((first + i) as u64)));
        }
        Wave {
            first,
            a,
            d,
            obs,
            last_action: vec![0.0; k * a],
            last_reward: vec![0.0; k],
            hidden: vec![0.0; k * d],
            live: (0..k).collect(),
        }
    }

    /// Takes the live episodes' step results (`actor` holds what they acted on): returns and
    /// lengths into `out`, the new inputs, and drops the episodes that ended or reached
    /// `max_steps`.
    fn advance(
        &mut self,
        results: Vec<StepResult>,
        actor: &Actor,
        max_steps: usize,
        out: &mut Episodes,
    ) {
        let (a, d, first) = (self.a, self.d, self.first);
        let mut still = Vec::with_capacity(self.live.len());
        for (j, (&i, r)) in self.live.iter().zip(results).enumerate() {
            out.returns[first + i] += r.reward;
            out.lengths[first + i] += 1;
            self.last_action[i * a..(i + 1) * a].copy_from_slice(&actor.action[j * a..(j + 1) * a]);
            self.last_reward[i] = r.reward as f32;
            self.hidden[i * d..(i + 1) * d].copy_from_slice(&actor.new_hidden[j * d..(j + 1) * d]);
            if !r.done() && out.lengths[first + i] < max_steps {
                still.push(i);
            }
            self.obs[i] = r.obs;
        }
        self.live = still;
    }
}

/// Deterministic evaluation of `policy` for `episodes` episodes of at most `max_steps` steps in
/// `venv` (up to `venv.len()` at once); episode `e` resets from `rng.fork(e)`, with a zero
/// recurrent state and a zero previous action (see the module docs).
pub fn evaluate(
    policy: Policy<'_>,
    venv: &mut dyn EvalEnvs,
    episodes: usize,
    max_steps: usize,
    rng: &Rng,
) -> Result<Episodes, EvalError> {
    check_evaluation(&policy, venv, episodes, max_steps)?;
    let dims = (policy.dims().1, policy.hidden_dim());
    let k_max = venv.len();
    let mut actor = Actor::new(policy, k_max);
    let mut out = Episodes { returns: vec![0.0; episodes], lengths: vec![0; episodes] };
    let mut first = 0;
    while first < episodes {
        let k = k_max.min(episodes - first);
        let mut wave = Wave::reset(venv, first, k, dims, rng);
        while !wave.live.is_empty() {
            let results = venv.step_some(&wave.live, actor.act(&wave))?;
            wave.advance(results, &actor, max_steps, &mut out);
        }
        first += k;
    }
    Ok(out)
}

/// Refuses settings [`evaluate`] cannot run and a policy that does not fit the environments.
fn check_evaluation(
    policy: &Policy<'_>,
    venv: &dyn EvalEnvs,
    episodes: usize,
    max_steps: usize,
) -> Result<(), EvalError> {
    let setting =
        |field, value: usize, why| Err(EvalError::Setting { field, value: value.to_string(), why });
    if episodes == 0 {
        return setting("episodes", 0, "must be positive");
    }
    if max_steps == 0 {
        return setting("max_steps", 0, "must be positive");
    }
    if venv.is_empty() {
        return setting("envs", 0, "need at least one environment");
    }
    let (s, a) = policy.dims();
    let (need_obs, need_act) = venv.dims();
    if (s, a) != (need_obs, need_act) {
        return Err(EvalError::Mismatch { env: venv.label(), obs: s, act: a, need_obs, need_act });
    }
    Ok(())
}

/// How to evaluate ([`evaluate_task`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSettings {
    /// Episodes. Default 10: the official MAPLE code's count (the appendix gives none; polixir
    /// OfflineRL evaluates 40).
    pub episodes: usize,
    /// Step cap per episode (also capped by the environment's `max_episode_steps`, 1000).
    /// Default 1000.
    pub max_steps: usize,
    /// Parallel environments. Default 10.
    pub envs: usize,
    /// Seed of the episode resets (`Rng::new(seed).fork(e)` for episode `e`). Default 0.
    pub seed: u64,
    /// Scales of the simulated model (MuJoCo only). Default none.
    pub perturbation: Perturbation,
}

impl Default for EvalSettings {
    fn default() -> Self {
        EvalSettings {
            episodes: 10,
            max_steps: 1000,
            envs: 10,
            seed: 0,
            perturbation: Perturbation::default(),
        }
    }
}

/// The outcome of [`evaluate_task`]: the episodes and their summary (what `eval.json` holds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// The task.
    pub task: Task,
    /// The settings used.
    pub settings: EvalSettings,
    /// Return per episode.
    pub returns: Vec<f64>,
    /// Length per episode.
    pub lengths: Vec<usize>,
    /// Mean return.
    pub return_mean: f64,
    /// Population standard deviation of the returns.
    pub return_std: f64,
    /// Mean episode length.
    pub length_mean: f64,
    /// D4RL-normalised score of the mean return (×100).
    pub normalized_score: f64,
    /// Population std of the per-episode normalised scores.
    pub normalized_score_std: f64,
    /// D4RL's random and expert reference returns used for the score.
    pub ref_scores: (f64, f64),
}

impl EvalSummary {
    /// Summarises `episodes` of `task` evaluated with `settings`.
    pub fn new(task: Task, settings: EvalSettings, episodes: Episodes) -> Self {
        let (lo, hi) = task.d4rl_ref_scores();
        let (return_mean, return_std) = mean_std(&episodes.returns);
        let lengths: Vec<f64> = episodes.lengths.iter().map(|&l| l as f64).collect();
        let length_mean = maple_core::stats::mean(&lengths);
        EvalSummary {
            task,
            settings,
            return_mean,
            return_std,
            length_mean,
            normalized_score: normalized_score(return_mean, lo, hi),
            normalized_score_std: 100.0 * return_std / (hi - lo),
            ref_scores: (lo, hi),
            returns: episodes.returns,
            lengths: episodes.lengths,
        }
    }
}

/// Evaluates `policy` in `env` (its perturbation replaced by `settings.perturbation`) with
/// `min(settings.envs, settings.episodes)` parallel environments, scored with `task`'s D4RL
/// reference returns.
pub fn evaluate_task(
    policy: Policy<'_>,
    task: Task,
    env: &EnvConfig,
    settings: &EvalSettings,
) -> Result<EvalSummary, EvalError> {
    if settings.envs == 0 {
        return Err(EvalError::Setting {
            field: "envs",
            value: "0".into(),
            why: "need at least one environment",
        });
    }
    if let Some(t) = env.task().filter(|t| *t != task) {
        return Err(EvalError::Setting {
            field: "env",
            value: t.name().into(),
            why: "the environment simulates another task than the one scored",
        });
    }
    let cfg = env.perturbed(settings.perturbation)?;
    let mut venv = cfg.build(settings.envs.min(settings.episodes.max(1)))?;
    let eps = evaluate(
        policy,
        venv.as_mut(),
        settings.episodes,
        settings.max_steps,
        &Rng::new(settings.seed),
    )?;
    Ok(EvalSummary::new(task, settings.clone(), eps))
}

/// The official code's robustness protocol (`performance_ns`, docs/REFERENCES.md): per task one
/// physical property scaled by ×0.5 and ×1.5 — HalfCheetah gravity, Hopper friction, Walker2d
/// body mass. `maple eval --perturb reference` evaluates each.
pub fn reference_perturbations(task: Task) -> Vec<Perturbation> {
    [0.5, 1.5]
        .into_iter()
        .map(|k| {
            let mut p = Perturbation::default();
            match task {
                Task::HalfCheetah => p.gravity = k,
                Task::Hopper => p.friction = k,
                Task::Walker2d => p.mass = k,
            }
            p
        })
        .collect()
}

/// The scales of `p` that differ from 1, by name, in the order gravity, friction, mass.
pub(crate) fn changed_scales(p: &Perturbation) -> impl Iterator<Item = (&'static str, f64)> {
    [("gravity", p.gravity), ("friction", p.friction), ("mass", p.mass)]
        .into_iter()
        .filter(|(_, v)| *v != 1.0)
}

/// A short label of a perturbation: `nominal`, or the scales that differ from 1, e.g.
/// `gravity×1.5`.
pub fn perturbation_label(p: &Perturbation) -> String {
    let parts: Vec<String> = changed_scales(p).map(|(k, v)| format!("{k}×{v}")).collect();
    if parts.is_empty() { "nominal".into() } else { parts.join(",") }
}

/// Parses `gravity=1.5,friction=0.8,mass=1.2` (any subset, any order; unnamed scales stay 1).
pub fn parse_perturbation(s: &str) -> Result<Perturbation, EvalError> {
    let bad = |value: &str, why| EvalError::Setting { field: "perturb", value: value.into(), why };
    let mut p = Perturbation::default();
    for part in s.split(',').map(str::trim).filter(|x| !x.is_empty()) {
        let (k, v) = part.split_once('=').ok_or_else(|| bad(part, "expected NAME=SCALE"))?;
        let v: f64 = v.trim().parse().map_err(|_| bad(part, "the scale must be a number"))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(part, "the scale must be positive and finite"));
        }
        match k.trim() {
            "gravity" => p.gravity = v,
            "friction" => p.friction = v,
            "mass" => p.mass = v,
            _ => return Err(bad(part, "the names are gravity, friction and mass")),
        }
    }
    Ok(p)
}

#[cfg(test)]
pub(crate) mod tests;
