//! The model-rollout engine (docs/REFERENCES.md R2.6): from start
//! points drawn out of the env pool (`s_t`, `a_{t−1}`, `r_{t−1}`, both stored hidden states), roll the
//! policy `H` steps inside the dynamics ensemble for every start at once and write the
//! windows, with their valid masks and start hidden states, as [`SequenceBatch`] rows ready
//! for the model pool.
//!
//! Per step `i` (always `H` steps; a row that has terminated is masked from then on and no
//! longer computed: the policy and the model see only the live rows, gathered):
//! 1. the policy acts **stochastically** on `(s, a_{i−1}, r_{i−1}, h)` ([`RolloutPolicy`]; `r_{i−1}`
//!    is read only by extractors with the reward input); with windows shorter than `H` the
//!    value extractor steps on the same input ([`RolloutPolicy::value_step`]);
//! 2. the model ([`RolloutModel`]) samples `(r, s′)` from the member chosen for each row
//!    ([`ModelChoice`]: one uniformly random elite per trajectory drawn at step 0, or a fresh
//!    one per step; or takes that member's mean, [`ModelSampling::Mean`]) and reports the
//!    penalty `U(s, a)` of the configured kind;
//! 3. termination is tested on the **unclipped** `s′` with the task's termination function;
//! 4. `U ← min(U, clip)`, the reward is penalised and clipped per [`RewardClip`];
//! 5. `s′` is clipped to [`RolloutBounds`] (data range widened by 5 %, then to at least
//!    `±100`); NaN entries become 0 (see below); the clipped state is stored and fed back;
//! 6. column `i` stores `s, a, a_{i−1}, r̃, r̃_{i−1}, d, s′, valid` with `valid_i = 1` iff no
//!    termination at any step `< i` (the terminal step itself is valid); with a window
//!    `W < H` ([`RolloutConfig::window`]) step `i` goes to row `⌊i/W⌋` of its start, column
//!    `i mod W` (see [`rollout`]).
//!
//! Random draws, in this order, all from the caller's `rng`: per step, the policy's action
//! noise, then (step 0 only for [`ModelChoice::PerTrajectory`], every step for
//! [`ModelChoice::PerStep`]) one `below(E)` per row for the member, then the model's sample
//! noise — each for the live rows only, in row order. The masked columns of a terminated row
//! hold its last state as `s` and `s′`, action 0, reward 0 (the references keep simulating
//! such rows; no loss reads them).
//!
//! ```
//! use maple_core::Rng;
//! use maple_data::{PoolDims, RolloutStarts, SequenceBatch};
//! use maple_env::{Task, termination::Variant};
//! use maple_train::rollout::*;
//!
//! /// s′ = s + a, r = 1, U = 0.5.
//! struct Shift;
//! impl RolloutModel for Shift {
//!     fn elites(&self) -> &[usize] { &[0] }
//!     fn step(&mut self, obs: &[f32], act: &[f32], _m: &[usize], _rng: &mut Rng,
//!             r: &mut [f32], next: &mut [f32], u: &mut [f32]) -> Result<(), RolloutError> {
//!         next.copy_from_slice(obs); // a standing still hopper
//!         let _ = act;
//!         r.fill(1.0); u.fill(0.5);
//!         Ok(())
//!     }
//! }
//! /// Always acts 0.01 on every dim.
//! struct Constant;
//! impl RolloutPolicy for Constant {
//!     fn act_batch(&mut self, _o: &[f32], _l: &[f32], _r: &[f32], h: &[f32], _n: usize,
//!                  _rng: &mut Rng, a: &mut [f32], nh: &mut [f32]) {
//!         a.fill(0.01); nh.copy_from_slice(h);
//!     }
//! }
//! let dims = PoolDims { hidden: 2, ..PoolDims::new(11, 3, 4) };
//! let mut starts = RolloutStarts::new(dims, 2);
//! starts.observations.iter_mut().step_by(11).for_each(|h| *h = 1.25); // standing hoppers
//! let cfg = RolloutConfig::new(Task::Hopper, 4);
//! let bounds = RolloutBounds::unbounded(11, -10.0, 10.0);
//! let mut out = SequenceBatch::new(dims, 2);
//! let stats = rollout(&mut Constant, &mut Shift, &starts, &cfg, &bounds, &mut Rng::new(0), &mut out)?;
//! assert_eq!(stats.valid_steps, 8);
//! assert!((out.rewards[0] - (1.0 - 0.25 * 0.5)).abs() < 1e-6);
//! # Ok::<(), RolloutError>(())
//! ```

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;
use maple_data::{RolloutStarts, SequenceBatch, Transitions};
use maple_dynamics::{Ensemble, MemberSet, Penalty, Prediction};
use maple_env::Task;
use maple_env::termination::{Variant, terminated};
use serde::{Deserialize, Serialize};

/// What can go wrong in a rollout.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// A setting cannot work.
    #[error("invalid rollout setting {field} = {value}: {why}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
    /// Buffers do not fit each other.
    #[error("rollout shape mismatch in {what}: expected {expected}, got {found}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Actual size.
        found: usize,
    },
    /// The dynamics ensemble refused the query.
    #[error(transparent)]
    Dynamics(#[from] maple_dynamics::DynamicsError),
}

/// Which dynamics member feeds each imagined trajectory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelChoice {
    /// One uniformly random elite per trajectory, drawn at step 0 and kept for all `H` steps
    /// (the paper; polixir).
    #[default]
    PerTrajectory,
    /// A fresh uniformly random elite for every row at every step (the official code).
    PerStep,
}

/// How the penalised reward is clipped (`r_min`, `r_max`: dataset reward extremes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum RewardClip {
    /// No clip: `r̃ = r − λU`.
    None,
    /// Official: `r̃ = r − λU`, then clipped to `[r_min − clip·λ·lower_scale, r_max]`
    /// (`lower_scale` = 1.2 for halfcheetah-medium-expert, else 1).
    Official {
        /// The factor `b` on the lower bound.
        lower_scale: f32,
    },
    /// polixir: the raw `r` clipped to `[r_min − clip·λ, r_max]` first, then `r̃ = r − λU`.
    Polixir,
}

impl Default for RewardClip {
    fn default() -> Self {
        RewardClip::Official { lower_scale: 1.0 }
    }
}

/// Rollout settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutConfig {
    /// The task (selects the termination function).
    pub task: Task,
    /// Which reference's termination rule.
    pub termination: Variant,
    /// Horizon `H` (steps per start). Reference: 10.
    pub horizon: usize,
    /// The stored window length `W`: a rollout fills `⌈H / W⌉` rows of `W` columns, each with
    /// both extractors' hidden states at its first step. `None` (the references) = `H`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<usize>,
    /// Penalty coefficient λ. Reference: 0.25.
    pub lambda: f32,
    /// Clip of the penalty `U` to `[0, clip]` (paper 40, official 20).
    pub penalty_clip: f32,
    /// The member assignment.
    pub model_choice: ModelChoice,
    /// The reward clip.
    pub reward_clip: RewardClip,
}

impl RolloutConfig {
    /// Official constants (λ 0.25, clip 20, official reward clip and termination) with the
    /// paper's per-trajectory member for `task` and horizon `horizon`.
    pub fn new(task: Task, horizon: usize) -> Self {
        RolloutConfig {
            task,
            termination: Variant::MapleOfficial,
            horizon,
            window: None,
            lambda: 0.25,
            penalty_clip: 20.0,
            model_choice: ModelChoice::PerTrajectory,
            reward_clip: RewardClip::default(),
        }
    }

    /// The stored window length: [`RolloutConfig::window`], or `H` when unset.
    pub fn window(&self) -> usize {
        self.window.unwrap_or(self.horizon)
    }

    /// Rows one start fills: `⌈H / W⌉`.
    pub fn windows_per_rollout(&self) -> usize {
        self.horizon.div_ceil(self.window().max(1))
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), RolloutError> {
        let bad = |field, value: String, why| Err(RolloutError::Config { field, value, why });
        if self.horizon == 0 {
            return bad("horizon", "0".into(), "must be positive");
        }
        if self.window.is_some_and(|w| w == 0 || w > self.horizon) {
            return bad("window", format!("{:?}", self.window), "must lie in 1..=horizon");
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return bad("lambda", self.lambda.to_string(), "must be finite and >= 0");
        }
        if !(self.penalty_clip.is_finite() && self.penalty_clip >= 0.0) {
            return bad("penalty_clip", self.penalty_clip.to_string(), "must be finite and >= 0");
        }
        if let RewardClip::Official { lower_scale } = self.reward_clip
            && !(lower_scale.is_finite() && lower_scale > 0.0)
        {
            return bad("reward_clip.lower_scale", lower_scale.to_string(), "must be positive");
        }
        Ok(())
    }
}

/// Data-derived clip ranges: per-dimension state bounds and the reward extremes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutBounds {
    /// `[S]` lower state bound.
    pub state_min: Vec<f32>,
    /// `[S]` upper state bound.
    pub state_max: Vec<f32>,
    /// Smallest dataset reward.
    pub reward_min: f32,
    /// Largest dataset reward.
    pub reward_max: f32,
}

impl RolloutBounds {
    /// The reference bounds from a dataset: per dimension of the observations and next
    /// observations, `[min − 0.05·range, max + 0.05·range]`, then widened to at least
    /// `[−100, 100]`; rewards' min and max. Non-finite values are skipped.
    pub fn from_transitions(t: &Transitions) -> Self {
        let s = t.obs_dim;
        let mut lo = vec![f32::INFINITY; s];
        let mut hi = vec![f32::NEG_INFINITY; s];
        for row in t.observations.chunks_exact(s).chain(t.next_observations.chunks_exact(s)) {
            for j in 0..s {
                if row[j].is_finite() {
                    lo[j] = lo[j].min(row[j]);
                    hi[j] = hi[j].max(row[j]);
                }
            }
        }
        for j in 0..s {
            if !lo[j].is_finite() {
                (lo[j], hi[j]) = (0.0, 0.0);
            }
            let w = hi[j] - lo[j];
            lo[j] = (lo[j] - 0.05 * w).min(-100.0);
            hi[j] = (hi[j] + 0.05 * w).max(100.0);
        }
        let fin = t.rewards.iter().copied().filter(|r| r.is_finite());
        let reward_min = fin.clone().fold(f32::INFINITY, f32::min);
        let reward_max = fin.fold(f32::NEG_INFINITY, f32::max);
        let (reward_min, reward_max) =
            if reward_min.is_finite() { (reward_min, reward_max) } else { (0.0, 0.0) };
        RolloutBounds { state_min: lo, state_max: hi, reward_min, reward_max }
    }

    /// States bounded only by `±f32::MAX` (tests), rewards in `[reward_min, reward_max]`.
    pub fn unbounded(obs_dim: usize, reward_min: f32, reward_max: f32) -> Self {
        RolloutBounds {
            state_min: vec![f32::MIN; obs_dim],
            state_max: vec![f32::MAX; obs_dim],
            reward_min,
            reward_max,
        }
    }
}

/// A batched stochastic policy with a recurrent state (the rollout engine's view of an agent).
pub trait RolloutPolicy {
    /// For `n` rows: consume `(obs[n, S], last_action[n, A], last_reward[n])` from
    /// `hidden[n, Hd]`, write a sampled action into `action[n, A]` and the new state into
    /// `new_hidden[n, Hd]`. All randomness from `rng`.
    #[allow(clippy::too_many_arguments)]
    fn act_batch(
        &mut self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    );

    /// For `n` rows: step the value extractor's recurrent state on `(obs[n, S],
    /// last_action[n, A], last_reward[n])` from `hidden[n, Hd]` into `new_hidden[n, Hd]`. Called only for
    /// rollouts stored in several windows ([`RolloutConfig::window`]), whose later windows start
    /// from the state it reaches. The default, for policies without a value extractor, keeps the
    /// state as it is.
    fn value_step(
        &mut self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        new_hidden: &mut [f32],
    ) {
        let _ = (obs, last_action, last_reward, n);
        new_hidden.copy_from_slice(hidden);
    }
}

/// The rows acted on at once by [`ContextSacPolicy`] (bounds the acting scratch).
pub const ACT_CHUNK_ROWS: usize = 4096;

/// [`RolloutPolicy`] for the MAPLE agent: sampled actions from [`ContextSac::act_into`], in
/// chunks of [`ACT_CHUNK_ROWS`] rows (one scratch reused; the draws are chunk by chunk, in
/// row order).
pub struct ContextSacPolicy<'a> {
    agent: &'a ContextSac,
    scratch: ContextActScratch,
}

impl<'a> ContextSacPolicy<'a> {
    /// Wraps `agent`.
    pub fn new(agent: &'a ContextSac) -> Self {
        ContextSacPolicy { scratch: agent.act_scratch(ACT_CHUNK_ROWS), agent }
    }
}

impl RolloutPolicy for ContextSacPolicy<'_> {
    fn act_batch(
        &mut self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let c = self.agent.config();
        let (s, a, d) = (c.obs_dim, c.act_dim, c.rnn_hidden);
        let mut r0 = 0;
        while r0 < n {
            let k = ACT_CHUNK_ROWS.min(n - r0);
            let r1 = r0 + k;
            self.agent.act_into(
                &obs[r0 * s..r1 * s],
                &last_action[r0 * a..r1 * a],
                &last_reward[r0..r1],
                &hidden[r0 * d..r1 * d],
                k,
                false,
                rng,
                &mut self.scratch,
                &mut action[r0 * a..r1 * a],
                &mut new_hidden[r0 * d..r1 * d],
            );
            r0 = r1;
        }
    }

    fn value_step(
        &mut self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        new_hidden: &mut [f32],
    ) {
        let sc = &mut self.scratch;
        self.agent.value_step_into(obs, last_action, last_reward, hidden, n, sc, new_hidden);
    }
}

/// A stochastic dynamics model for rollouts (the ensemble, or an exact model in tests).
pub trait RolloutModel {
    /// The members a trajectory may be assigned to (the elites), as indices accepted by
    /// [`RolloutModel::step`].
    fn elites(&self) -> &[usize];
    /// For `n = members.len()` rows: sample `(reward[n], next_obs[n, S])` from member
    /// `members[r]` for row `r` given `obs[n, S]`, `act[n, A]`, and write the (unclipped)
    /// penalty `U(s, a)` into `penalty[n]`.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError>;
}

/// What [`EnsembleModel`] reads off a row's member.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelSampling {
    /// One Gaussian sample `μ + σ·ε` (training rollouts, both references).
    #[default]
    Sample,
    /// The member's mean `μ`, no noise and no random draws (the official code's `vis`
    /// analysis, Appendix F.5).
    Mean,
}

/// [`RolloutModel`] for the fitted ensemble: every member on every row
/// ([`Ensemble::predict_into`], the blocked fast path, into reused buffers) — only the elites
/// when the penalty is over the elites ([`Ensemble::predict_members_into`]) — one Gaussian
/// sample per row from its member (or its mean: [`EnsembleModel::with_sampling`]), and the
/// configured [`Penalty`].
pub struct EnsembleModel<'a> {
    ensemble: &'a Ensemble,
    penalty: Penalty,
    sampling: ModelSampling,
    pred: Prediction,
    /// The members one step predicts, and the per-member flags that build it (reused).
    needed: Vec<usize>,
    wanted: Vec<bool>,
}

impl<'a> EnsembleModel<'a> {
    /// Wraps `ensemble` with penalty `penalty`, sampling each row's member.
    pub fn new(ensemble: &'a Ensemble, penalty: Penalty) -> Self {
        EnsembleModel {
            ensemble,
            penalty,
            sampling: ModelSampling::Sample,
            pred: Prediction::default(),
            needed: Vec::new(),
            wanted: Vec::new(),
        }
    }

    /// The same model reading `sampling` off each row's member.
    pub fn with_sampling(self, sampling: ModelSampling) -> Self {
        EnsembleModel { sampling, ..self }
    }
}

impl RolloutModel for EnsembleModel<'_> {
    fn elites(&self) -> &[usize] {
        self.ensemble.elites()
    }

    fn step(
        &mut self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError> {
        let n = members.len();
        // Trajectories are assigned elites; a penalty over the elites then needs no other member.
        let elites_only = matches!(
            self.penalty,
            Penalty::MaxStdNorm { members: MemberSet::Elites }
                | Penalty::Disagreement { members: MemberSet::Elites }
                | Penalty::EnsembleStd { members: MemberSet::Elites }
        );
        if elites_only {
            // The elites, and any other member a row was given (`RolloutStarts::members`).
            let k = self.ensemble.members();
            self.wanted.clear();
            self.wanted.resize(k, false);
            let mut outside = None;
            for &m in self.ensemble.elites().iter().chain(members) {
                match self.wanted.get_mut(m) {
                    Some(w) => *w = true,
                    None => outside = Some(m),
                }
            }
            self.needed.clear();
            self.needed.extend((0..k).filter(|&j| self.wanted[j]));
            // A member past the ensemble goes to the predictor, which refuses it by name.
            self.needed.extend(outside);
            self.ensemble.predict_members_into(obs, act, n, &self.needed, &mut self.pred)?;
        } else {
            self.ensemble.predict_into(obs, act, n, &mut self.pred)?;
        }
        match self.sampling {
            ModelSampling::Sample => self.pred.sample(members, rng, reward, next_obs)?,
            ModelSampling::Mean => self.pred.means(members, reward, next_obs)?,
        }
        self.ensemble.penalty(&self.pred, self.penalty, penalty)?;
        Ok(())
    }
}

/// The live rows' inputs and outputs of one step, gathered (see [`rollout`]).
#[derive(Default)]
struct Compact {
    obs: Vec<f32>,
    last: Vec<f32>,
    last_r: Vec<f32>,
    hid: Vec<f32>,
    act: Vec<f32>,
    new_hid: Vec<f32>,
    vhid: Vec<f32>,
    new_vhid: Vec<f32>,
    members: Vec<usize>,
    rew: Vec<f32>,
    next: Vec<f32>,
    pen: Vec<f32>,
}

impl Compact {
    /// Sizes every buffer for `k` rows (they only shrink after the first resize); the value
    /// states only when they are tracked (`dv = d`, else 0).
    fn resize(&mut self, k: usize, s: usize, a: usize, d: usize, dv: usize) {
        for (v, w) in [
            (&mut self.obs, s),
            (&mut self.last, a),
            (&mut self.last_r, 1),
            (&mut self.hid, d),
            (&mut self.act, a),
            (&mut self.new_hid, d),
            (&mut self.vhid, dv),
            (&mut self.new_vhid, dv),
            (&mut self.rew, 1),
            (&mut self.next, s),
            (&mut self.pen, 1),
        ] {
            v.resize(k * w, 0.0);
        }
        self.members.resize(k, 0);
    }
}

/// What one rollout produced (over valid steps unless said otherwise).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RolloutStats {
    /// Start rows rolled out.
    pub rows: usize,
    /// Valid `(row, step)` entries written.
    pub valid_steps: usize,
    /// Rows that terminated within `H` steps.
    pub terminated: usize,
    /// Mean clipped penalty `U`.
    pub penalty_mean: f64,
    /// Largest clipped penalty `U`.
    pub penalty_max: f32,
    /// Mean raw model reward `r`.
    pub reward_raw_mean: f64,
    /// Mean stored reward `r̃` (penalised, clipped).
    pub reward_mean: f64,
    /// Entries whose `s′` was changed by the state clip (NaN included).
    pub state_clipped: usize,
    /// Rows whose rollout was ended by the state bound: terminated with some dimension of the
    /// predicted `s′` outside (−100, 100) or not finite (the other terminations are posture).
    #[serde(default)]
    pub bound_cut: usize,
}

/// Rolls `policy` for `cfg.horizon` steps in `model` from every start in `starts`, writing
/// the windows into `out`. `out.dims.horizon` must equal the window `W = cfg.window()` and its
/// hidden width the starts'. With `W = H` (the references) start `r` is row `r` and
/// `out.rows = starts.n`. With `W < H` start `r` fills rows `r·⌈H/W⌉ + k` (step `i` in row
/// `k = i / W`, column `i mod W`), each row's hidden states being both extractors' states
/// before its first step (the value extractor stepped alongside the policy:
/// [`RolloutPolicy::value_step`]); columns past `H` are padding (`valid = 0`) and rows that
/// begin after their trajectory's termination are dropped, the rest keeping their order, so
/// `out.rows` counts the windows kept. See the module docs for every step and for the order
/// of random draws (the value steps draw nothing).
pub fn rollout(
    policy: &mut impl RolloutPolicy,
    model: &mut impl RolloutModel,
    starts: &RolloutStarts,
    cfg: &RolloutConfig,
    bounds: &RolloutBounds,
    rng: &mut Rng,
    out: &mut SequenceBatch,
) -> Result<RolloutStats, RolloutError> {
    cfg.validate()?;
    let dims = out.dims;
    let (n, h, s, a, d) = (starts.n, cfg.horizon, dims.obs_dim, dims.act_dim, dims.hidden);
    let (w, nw) = (cfg.window(), cfg.windows_per_rollout());
    // The value extractor's state is needed only where a later window starts.
    let dv = if nw > 1 { d } else { 0 };
    let shape = |what, expected: usize, found: usize| {
        if expected == found { Ok(()) } else { Err(RolloutError::Shape { what, expected, found }) }
    };
    shape("out.dims.horizon", w, dims.horizon)?;
    shape("starts.observations", n * s, starts.observations.len())?;
    shape("starts.last_actions", n * a, starts.last_actions.len())?;
    shape("starts.last_rewards", n, starts.last_rewards.len())?;
    shape("starts.policy_hidden", n * d, starts.policy_hidden.len())?;
    shape("starts.value_hidden", n * d, starts.value_hidden.len())?;
    if let Some(m) = &starts.members {
        shape("starts.members", n, m.len())?;
    }
    shape("bounds.state_min", s, bounds.state_min.len())?;
    shape("bounds.state_max", s, bounds.state_max.len())?;
    if out.capacity() < n * nw {
        return Err(RolloutError::Shape {
            what: "out capacity (rows)",
            expected: n * nw,
            found: out.capacity(),
        });
    }
    let elites = model.elites().to_vec();
    if elites.is_empty() {
        return Err(RolloutError::Config {
            field: "model.elites",
            value: "[]".into(),
            why: "need at least one member",
        });
    }
    out.rows = n * nw;
    // Start `r`, step `i` → its column in `out`.
    let column = |r: usize, i: usize| (r * nw + i / w) * w + i % w;

    let mut obs = starts.observations.clone();
    let mut last = starts.last_actions.clone();
    // The previous step's stored reward, `r_{t−1}` of the extractors that read it.
    let mut last_r = starts.last_rewards.clone();
    let mut hid = starts.policy_hidden.clone();
    let mut new_hid = vec![0.0f32; n * d];
    let mut vhid = if dv > 0 { starts.value_hidden.clone() } else { Vec::new() };
    let mut new_vhid = vec![0.0f32; n * dv];
    let mut act = vec![0.0f32; n * a];
    let mut rew = vec![0.0f32; n];
    let mut next = vec![0.0f32; n * s];
    let mut pen = vec![0.0f32; n];
    let mut members = vec![0usize; n];
    let mut alive = vec![true; n];
    // The live rows once some have terminated, and their gathered inputs and outputs.
    let mut live: Vec<usize> = Vec::with_capacity(n);
    let mut c = Compact::default();

    let (lam, clip) = (cfg.lambda, cfg.penalty_clip);
    let (r_lo, r_hi) = match cfg.reward_clip {
        RewardClip::None => (f32::NEG_INFINITY, f32::INFINITY),
        RewardClip::Official { lower_scale } => {
            (bounds.reward_min - clip * lam * lower_scale, bounds.reward_max)
        }
        RewardClip::Polixir => (bounds.reward_min - clip * lam, bounds.reward_max),
    };
    let mut st = RolloutStats { rows: n, ..RolloutStats::default() };

    for i in 0..h {
        if i % w == 0 {
            // A window starts: both extractors' states before its first step.
            let v_from = if dv > 0 { &vhid } else { &starts.value_hidden };
            for r in 0..n {
                let row = r * nw + i / w;
                out.policy_hidden[row * d..(row + 1) * d].copy_from_slice(&hid[r * d..(r + 1) * d]);
                out.value_hidden[row * d..(row + 1) * d]
                    .copy_from_slice(&v_from[r * d..(r + 1) * d]);
            }
        }
        live.clear();
        live.extend((0..n).filter(|&r| alive[r]));
        if live.len() == n {
            policy.act_batch(&obs, &last, &last_r, &hid, n, rng, &mut act, &mut new_hid);
            if dv > 0 {
                policy.value_step(&obs, &last, &last_r, &vhid, n, &mut new_vhid);
            }
            if let (0, Some(given)) = (i, &starts.members) {
                members.copy_from_slice(given);
            } else if starts.members.is_none()
                && (i == 0 || cfg.model_choice == ModelChoice::PerStep)
            {
                for m in members.iter_mut() {
                    *m = elites[rng.below(elites.len())];
                }
            }
            model.step(&obs, &act, &members, rng, &mut rew, &mut next, &mut pen)?;
        } else {
            let k = live.len();
            c.resize(k, s, a, d, dv);
            for (j, &r) in live.iter().enumerate() {
                c.obs[j * s..(j + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
                c.last[j * a..(j + 1) * a].copy_from_slice(&last[r * a..(r + 1) * a]);
                c.last_r[j] = last_r[r];
                c.hid[j * d..(j + 1) * d].copy_from_slice(&hid[r * d..(r + 1) * d]);
                if dv > 0 {
                    c.vhid[j * d..(j + 1) * d].copy_from_slice(&vhid[r * d..(r + 1) * d]);
                }
            }
            if k > 0 {
                let (o, l, lr) = (&c.obs, &c.last, &c.last_r);
                policy.act_batch(o, l, lr, &c.hid, k, rng, &mut c.act, &mut c.new_hid);
                if dv > 0 {
                    policy.value_step(o, l, lr, &c.vhid, k, &mut c.new_vhid);
                }
                for (j, &r) in live.iter().enumerate() {
                    if cfg.model_choice == ModelChoice::PerStep && starts.members.is_none() {
                        members[r] = elites[rng.below(elites.len())];
                    }
                    c.members[j] = members[r];
                }
                model.step(&c.obs, &c.act, &c.members, rng, &mut c.rew, &mut c.next, &mut c.pen)?;
            }
            // Terminated rows stand still: s′ = s, a = 0, r = 0, U = 0 (all masked).
            act.fill(0.0);
            rew.fill(0.0);
            pen.fill(0.0);
            next.copy_from_slice(&obs);
            new_hid.copy_from_slice(&hid);
            new_vhid.copy_from_slice(&vhid);
            for (j, &r) in live.iter().enumerate() {
                act[r * a..(r + 1) * a].copy_from_slice(&c.act[j * a..(j + 1) * a]);
                new_hid[r * d..(r + 1) * d].copy_from_slice(&c.new_hid[j * d..(j + 1) * d]);
                if dv > 0 {
                    new_vhid[r * d..(r + 1) * d].copy_from_slice(&c.new_vhid[j * d..(j + 1) * d]);
                }
                next[r * s..(r + 1) * s].copy_from_slice(&c.next[j * s..(j + 1) * s]);
                rew[r] = c.rew[j];
                pen[r] = c.pen[j];
            }
        }
        for r in 0..n {
            let valid = alive[r];
            let done = terminated(cfg.task, cfg.termination, &next[r * s..(r + 1) * s]);
            let raw_out_of_bound =
                next[r * s..(r + 1) * s].iter().any(|x| !x.is_finite() || x.abs() >= 100.0);
            let u = pen[r].clamp(0.0, clip);
            let u = if u.is_nan() { clip } else { u };
            let raw = rew[r];
            let penalised = match cfg.reward_clip {
                RewardClip::Polixir => raw.clamp(r_lo, r_hi) - lam * u,
                _ => (raw - lam * u).clamp(r_lo, r_hi),
            };
            let penalised = if penalised.is_nan() { r_lo.max(-1e6) } else { penalised };
            for j in 0..s {
                let x = &mut next[r * s + j];
                let c = if x.is_nan() {
                    0.0
                } else {
                    x.clamp(bounds.state_min[j], bounds.state_max[j])
                };
                if valid && c != *x {
                    st.state_clipped += 1;
                }
                *x = c;
            }
            let col = column(r, i);
            out.observations[col * s..(col + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
            out.actions[col * a..(col + 1) * a].copy_from_slice(&act[r * a..(r + 1) * a]);
            out.last_actions[col * a..(col + 1) * a].copy_from_slice(&last[r * a..(r + 1) * a]);
            out.next_observations[col * s..(col + 1) * s]
                .copy_from_slice(&next[r * s..(r + 1) * s]);
            out.rewards[col] = penalised;
            out.last_rewards[col] = last_r[r];
            if valid {
                last_r[r] = penalised;
            }
            out.terminals[col] = if valid && done { 1.0 } else { 0.0 };
            out.valid[col] = if valid { 1.0 } else { 0.0 };
            if valid {
                st.valid_steps += 1;
                st.penalty_mean += u as f64;
                st.penalty_max = st.penalty_max.max(u);
                st.reward_raw_mean += raw as f64;
                st.reward_mean += penalised as f64;
                if done {
                    st.terminated += 1;
                    alive[r] = false;
                    if raw_out_of_bound {
                        st.bound_cut += 1;
                    }
                }
            }
        }
        std::mem::swap(&mut obs, &mut next);
        last.copy_from_slice(&act);
        std::mem::swap(&mut hid, &mut new_hid);
        std::mem::swap(&mut vhid, &mut new_vhid);
    }
    if nw > 1 {
        pad_last_windows(out, n, h, nw, &obs, &last, &last_r);
        out.rows = keep_started_windows(out, n * nw);
    }
    let v = st.valid_steps.max(1) as f64;
    st.penalty_mean /= v;
    st.reward_raw_mean /= v;
    st.reward_mean /= v;
    Ok(st)
}

/// The columns `H..⌈H/W⌉·W` of each start's last window: masked padding, as a terminated row's
/// columns are (its last state as `s` and `s′`, action 0, reward 0, `valid = 0`).
fn pad_last_windows(
    out: &mut SequenceBatch,
    n: usize,
    h: usize,
    nw: usize,
    obs: &[f32],
    last: &[f32],
    last_r: &[f32],
) {
    let (w, s, a) = (out.dims.horizon, out.dims.obs_dim, out.dims.act_dim);
    for r in 0..n {
        for i in h..nw * w {
            let col = (r * nw + i / w) * w + i % w;
            out.observations[col * s..(col + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
            out.next_observations[col * s..(col + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
            out.actions[col * a..(col + 1) * a].fill(0.0);
            out.last_actions[col * a..(col + 1) * a].copy_from_slice(&last[r * a..(r + 1) * a]);
            out.rewards[col] = 0.0;
            out.last_rewards[col] = last_r[r];
            out.terminals[col] = 0.0;
            out.valid[col] = 0.0;
        }
    }
}

/// Moves the windows among the first `rows` of `out` whose first column is valid to the front,
/// in order, and returns their count (a window that begins after its trajectory terminated
/// holds no step).
fn keep_started_windows(out: &mut SequenceBatch, rows: usize) -> usize {
    let (w, s, a, d) = (out.dims.horizon, out.dims.obs_dim, out.dims.act_dim, out.dims.hidden);
    let mut kept = 0;
    for row in 0..rows {
        if out.valid[row * w] == 0.0 {
            continue;
        }
        if kept != row {
            let mv = |v: &mut Vec<f32>, width: usize| {
                v.copy_within(row * width..(row + 1) * width, kept * width);
            };
            mv(&mut out.observations, w * s);
            mv(&mut out.actions, w * a);
            mv(&mut out.last_actions, w * a);
            mv(&mut out.rewards, w);
            mv(&mut out.last_rewards, w);
            mv(&mut out.terminals, w);
            mv(&mut out.valid, w);
            mv(&mut out.next_observations, w * s);
            mv(&mut out.policy_hidden, d);
            mv(&mut out.value_hidden, d);
        }
        kept += 1;
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use maple_data::PoolDims;

    /// Exact model, S = 2 (hopper-like termination is not used: walker2d needs S ≥ 2 too, we
    /// use HalfCheetah with the official rule: terminates iff some |dim| ≥ 100).
    /// Member k: s′ = s + a + (k, 0), r = 10·k + s[0], U = 3·(k + 1) (so clip 5 bites for
    /// k ≥ 1). No randomness.
    struct Exact {
        elites: Vec<usize>,
        seen: Vec<Vec<usize>>,
    }
    impl RolloutModel for Exact {
        fn elites(&self) -> &[usize] {
            &self.elites
        }
        fn step(
            &mut self,
            obs: &[f32],
            act: &[f32],
            members: &[usize],
            _rng: &mut Rng,
            reward: &mut [f32],
            next: &mut [f32],
            penalty: &mut [f32],
        ) -> Result<(), RolloutError> {
            self.seen.push(members.to_vec());
            for (r, &k) in members.iter().enumerate() {
                next[2 * r] = obs[2 * r] + act[r] + k as f32;
                next[2 * r + 1] = obs[2 * r + 1] + act[r];
                reward[r] = 10.0 * k as f32 + obs[2 * r];
                penalty[r] = 3.0 * (k as f32 + 1.0);
            }
            Ok(())
        }
    }

    /// Acts `a = last_a + 1` (A = 1) and counts steps in the hidden state (hidden = 1).
    struct Counter;
    impl RolloutPolicy for Counter {
        fn act_batch(
            &mut self,
            _obs: &[f32],
            last: &[f32],
            _last_r: &[f32],
            hidden: &[f32],
            n: usize,
            _rng: &mut Rng,
            action: &mut [f32],
            new_hidden: &mut [f32],
        ) {
            for r in 0..n {
                action[r] = last[r] + 1.0;
                new_hidden[r] = hidden[r] + 1.0;
            }
        }
        /// The value state counts down.
        fn value_step(
            &mut self,
            _o: &[f32],
            _l: &[f32],
            _r: &[f32],
            h: &[f32],
            n: usize,
            nh: &mut [f32],
        ) {
            for r in 0..n {
                nh[r] = h[r] - 1.0;
            }
        }
    }

    /// A rollout of `H = 7` stored in windows of `W = 3`: the same steps as one window of 7, cut
    /// into rows of 3 (the last padded), each row starting from both extractors' states at its
    /// first step, and the row that would begin after its trajectory's termination dropped.
    #[test]
    fn a_rollout_in_windows_holds_the_same_steps_cut_at_the_window() {
        // Start 0 (s₀ = 90) reaches 100 at step 3 and terminates there; start 1 never does.
        let st = starts(&[90.0, 0.0]);
        let one = |window: Option<usize>, rows: usize| {
            let c = RolloutConfig { window, ..cfg(7, ModelChoice::PerTrajectory) };
            let mut out = SequenceBatch::new(dims(c.window()), rows);
            let mut model = Exact { elites: vec![0], seen: vec![] };
            let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
            let stats =
                rollout(&mut Counter, &mut model, &st, &c, &bounds, &mut Rng::new(5), &mut out)
                    .unwrap();
            (out, stats)
        };
        let (whole, whole_stats) = one(None, 2);
        assert_eq!(whole.rows, 2);
        // Too small an output for ⌈7/3⌉ = 3 windows per start is refused.
        let c = RolloutConfig { window: Some(3), ..cfg(7, ModelChoice::PerTrajectory) };
        let mut small = SequenceBatch::new(dims(3), 5);
        let e = rollout(
            &mut Counter,
            &mut Exact { elites: vec![0], seen: vec![] },
            &st,
            &c,
            &RolloutBounds::unbounded(2, -1e9, 1e9),
            &mut Rng::new(5),
            &mut small,
        );
        assert!(matches!(e, Err(RolloutError::Shape { expected: 6, .. })), "{e:?}");
        let (cut, stats) = one(Some(3), 6);
        assert_eq!(stats, whole_stats);
        // Start 0 keeps windows 0 and 1 (steps 0-2, 3-5; it ends at step 3), start 1 all three.
        assert_eq!(cut.rows, 5);
        let kept = [(0, 0), (0, 1), (1, 0), (1, 1), (1, 2)];
        for (row, &(r, k)) in kept.iter().enumerate() {
            // Counter: the policy state counts steps up from 7 + r, the value state down from
            // −1 − r, and neither moves after a termination.
            let steps = (3 * k).min(if r == 0 { 4 } else { 7 }) as f32;
            assert_eq!(cut.policy_hidden[row], 7.0 + r as f32 + steps, "row {row}");
            assert_eq!(cut.value_hidden[row], -1.0 - r as f32 - steps, "row {row}");
            for c in 0..3 {
                let (i, got) = (3 * k + c, row * 3 + c);
                if i >= 7 {
                    assert_eq!(cut.valid[got], 0.0, "padding of row {row}");
                    continue;
                }
                let want = r * 7 + i;
                assert_eq!(cut.valid[got], whole.valid[want], "row {row} step {i}");
                assert_eq!(cut.rewards[got], whole.rewards[want]);
                assert_eq!(cut.terminals[got], whole.terminals[want]);
                assert_eq!(cut.actions[got], whole.actions[want]);
                assert_eq!(cut.last_actions[got], whole.last_actions[want]);
                assert_eq!(
                    cut.observations[got * 2..got * 2 + 2],
                    whole.observations[want * 2..want * 2 + 2]
                );
                assert_eq!(
                    cut.next_observations[got * 2..got * 2 + 2],
                    whole.next_observations[want * 2..want * 2 + 2]
                );
            }
        }
        assert_eq!(whole.terminals[3], 1.0, "start 0 terminates at step 3");
        assert_eq!(cut.valid_count(), whole.valid_count());
        // A window longer than the horizon is refused.
        let bad = RolloutConfig { window: Some(8), ..cfg(7, ModelChoice::PerTrajectory) };
        assert!(matches!(bad.validate(), Err(RolloutError::Config { field: "window", .. })));
    }

    fn dims(h: usize) -> PoolDims {
        PoolDims { hidden: 1, ..PoolDims::new(2, 1, h) }
    }

    fn cfg(h: usize, choice: ModelChoice) -> RolloutConfig {
        RolloutConfig {
            task: Task::HalfCheetah,
            termination: Variant::MapleOfficial,
            horizon: h,
            window: None,
            lambda: 0.5,
            penalty_clip: 5.0,
            model_choice: choice,
            reward_clip: RewardClip::None,
        }
    }

    fn starts(first: &[f32]) -> RolloutStarts {
        let mut st = RolloutStarts::new(dims(1), first.len());
        for (r, &x) in first.iter().enumerate() {
            st.observations[2 * r] = x;
            st.observations[2 * r + 1] = 0.0;
            st.last_actions[r] = 0.0;
            st.policy_hidden[r] = 7.0 + r as f32;
            st.value_hidden[r] = -1.0 - r as f32;
        }
        st
    }

    /// `RolloutStarts::members` fixes each row's member for every step, whatever the model
    /// choice (Appendix F.5's per-member rollouts); a list of the wrong length is an error.
    #[test]
    fn given_members_are_used_for_every_step() {
        let h = 3;
        for choice in [ModelChoice::PerTrajectory, ModelChoice::PerStep] {
            let mut model = Exact { elites: vec![0], seen: vec![] };
            let mut out = SequenceBatch::new(dims(h), 2);
            let mut st = starts(&[0.0, 1.0]);
            st.members = Some(vec![2, 5]);
            let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
            let cfg = cfg(h, choice);
            rollout(&mut Counter, &mut model, &st, &cfg, &bounds, &mut Rng::new(3), &mut out)
                .unwrap();
            assert_eq!(model.seen, vec![vec![2, 5]; h], "{choice:?}");
            // Member k adds k to s′[0] (the Exact model): row 0 on member 2 from 0 with a = 1.
            assert_eq!(out.next_observations[0], 0.0 + 1.0 + 2.0);
            st.members = Some(vec![2]);
            let e =
                rollout(&mut Counter, &mut model, &st, &cfg, &bounds, &mut Rng::new(3), &mut out);
            assert!(matches!(e, Err(RolloutError::Shape { what: "starts.members", .. })), "{e:?}");
        }
    }

    #[test]
    fn windows_penalties_masks_and_terminations_are_exact() {
        // One member (k = 0): s′[0] = s[0] + a, a = 1, 2, 3, 4; s′[1] = s[1] + a.
        // Row 0 starts at 0: s[0] = 0, 1, 3, 6, 10: never terminates (|dim| < 100).
        // Row 1 starts at 95: s′ = 96, 98 (alive), 101 at step 2 → terminal, step 3 masked.
        let h = 4;
        let mut model = Exact { elites: vec![0], seen: vec![] };
        let mut out = SequenceBatch::new(dims(h), 2);
        let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
        let st = rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0, 95.0]),
            &cfg(h, ModelChoice::PerTrajectory),
            &bounds,
            &mut Rng::new(1),
            &mut out,
        )
        .unwrap();
        assert_eq!(out.rows, 2);
        let s0: Vec<f32> = (0..h).map(|i| out.observations[2 * i]).collect();
        assert_eq!(s0, [0.0, 1.0, 3.0, 6.0]);
        let n0: Vec<f32> = (0..h).map(|i| out.next_observations[2 * i]).collect();
        assert_eq!(n0, [1.0, 3.0, 6.0, 10.0]);
        assert_eq!(out.actions[..h], [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(out.last_actions[..h], [0.0, 1.0, 2.0, 3.0]);
        // U = 3 (below the clip 5), λ = 0.5: r̃ = s[0] − 1.5.
        assert_eq!(out.rewards[..h], [-1.5, -0.5, 1.5, 4.5]);
        assert_eq!(out.valid[..h], [1.0; 4]);
        assert_eq!(out.terminals[..h], [0.0; 4]);
        // Row 1.
        let n1: Vec<f32> = (0..h).map(|i| out.next_observations[(h + i) * 2]).collect();
        assert_eq!(n1[..3], [96.0, 98.0, 101.0]);
        assert_eq!(out.valid[h..2 * h], [1.0, 1.0, 1.0, 0.0]);
        assert_eq!(out.terminals[h..2 * h], [0.0, 0.0, 1.0, 0.0]);
        // Start hidden states stored, not the rolled ones.
        assert_eq!(out.policy_hidden[..2], [7.0, 8.0]);
        assert_eq!(out.value_hidden[..2], [-1.0, -2.0]);
        assert_eq!((st.valid_steps, st.terminated), (7, 1));
        assert_eq!(st.bound_cut, 1, "row 1 was cut by the state bound (101 ≥ 100)");
        assert!((st.penalty_mean - 3.0).abs() < 1e-12);
        assert_eq!(st.penalty_max, 3.0);
        assert_eq!(model.seen.len(), h);
        // After its termination row 1 is no longer computed: step 3 queried only row 0, and
        // row 1's masked column stands still at its last state with action and reward 0.
        assert_eq!(model.seen.iter().map(Vec::len).collect::<Vec<_>>(), [2, 2, 2, 1]);
        let c = h + 3;
        assert_eq!(out.observations[2 * c], 101.0);
        assert_eq!(out.next_observations[2 * c], 101.0);
        assert_eq!((out.actions[c], out.rewards[c]), (0.0, 0.0));
    }

    #[test]
    fn penalty_clip_reward_clips_and_state_clip() {
        // Member 1: U = 6 → clipped to 5; r = 10 + s[0]; s′[0] = s[0] + a + 1.
        let h = 2;
        let mk = |rc| RolloutConfig { reward_clip: rc, ..cfg(h, ModelChoice::PerTrajectory) };
        let bounds = RolloutBounds {
            state_min: vec![-100.0, -100.0],
            state_max: vec![2.5, 100.0],
            reward_min: 0.0,
            reward_max: 10.5,
        };
        let run = |rc| {
            let mut model = Exact { elites: vec![1], seen: vec![] };
            let mut out = SequenceBatch::new(dims(h), 1);
            let st = rollout(
                &mut Counter,
                &mut model,
                &starts(&[0.0]),
                &mk(rc),
                &bounds,
                &mut Rng::new(0),
                &mut out,
            )
            .unwrap();
            (out, st)
        };
        // Step 0: s = 0, a = 1, s′[0] = 2 (inside), r = 10. Step 1: s = 2, a = 2, s′[0] = 5 →
        // clipped to 2.5, r = 12.
        let (out, st) = run(RewardClip::None);
        assert_eq!(out.rewards[..2], [10.0 - 2.5, 12.0 - 2.5]);
        assert_eq!(out.next_observations[2], 2.5);
        assert_eq!(out.observations[2], 2.0);
        assert_eq!(st.state_clipped, 1);
        assert_eq!(st.penalty_max, 5.0);
        // Official: clip after the penalty to [0 − 5·0.5·1, 10.5].
        let (out, _) = run(RewardClip::Official { lower_scale: 1.0 });
        assert_eq!(out.rewards[..2], [7.5, 9.5]);
        // polixir: raw r clipped to [−2.5, 10.5] first, then − λU.
        let (out, _) = run(RewardClip::Polixir);
        assert_eq!(out.rewards[..2], [10.0 - 2.5, 10.5 - 2.5]);
        // Lower bounds bite.
        let low = RolloutBounds { reward_min: 11.0, ..bounds.clone() };
        let mut out = SequenceBatch::new(dims(h), 1);
        let mut model = Exact { elites: vec![1], seen: vec![] };
        rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0]),
            &RolloutConfig {
                reward_clip: RewardClip::Official { lower_scale: 1.2 },
                ..mk(RewardClip::None)
            },
            &RolloutBounds { reward_max: 100.0, ..low },
            &mut Rng::new(0),
            &mut out,
        )
        .unwrap();
        // [11 − 5·0.5·1.2, 100] = [8, 100]: 7.5 → 8, 9.5 stays.
        assert_eq!(out.rewards[..2], [8.0, 9.5]);
    }

    #[test]
    fn member_fixed_per_trajectory_and_redrawn_per_step() {
        let h = 6;
        let n = 64;
        let first = vec![0.0; n];
        for choice in [ModelChoice::PerTrajectory, ModelChoice::PerStep] {
            let mut model = Exact { elites: vec![0, 2, 5], seen: vec![] };
            let mut out = SequenceBatch::new(dims(h), n);
            let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
            let mut c = cfg(h, choice);
            c.lambda = 0.0;
            rollout(
                &mut Counter,
                &mut model,
                &starts(&first),
                &c,
                &bounds,
                &mut Rng::new(3),
                &mut out,
            )
            .unwrap();
            assert!(model.seen.iter().flatten().all(|k| [0, 2, 5].contains(k)));
            let changed = (0..n).filter(|&r| (1..h).any(|i| model.seen[i][r] != model.seen[0][r]));
            match choice {
                ModelChoice::PerTrajectory => {
                    assert_eq!(changed.count(), 0);
                    // Every elite is used by some row.
                    for k in [0, 2, 5] {
                        assert!(model.seen[0].contains(&k));
                    }
                }
                ModelChoice::PerStep => assert!(changed.count() > n / 2),
            }
        }
    }

    #[test]
    fn same_seed_same_windows_and_bad_inputs_refused() {
        let h = 3;
        let run = |seed| {
            let mut model = Exact { elites: vec![0, 1, 2], seen: vec![] };
            let mut out = SequenceBatch::new(dims(h), 8);
            let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
            rollout(
                &mut Counter,
                &mut model,
                &starts(&[0.0; 8]),
                &cfg(h, ModelChoice::PerStep),
                &bounds,
                &mut Rng::new(seed),
                &mut out,
            )
            .unwrap();
            out.rewards
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
        let mut model = Exact { elites: vec![0], seen: vec![] };
        let bounds = RolloutBounds::unbounded(2, 0.0, 1.0);
        let mut out = SequenceBatch::new(dims(h), 8);
        let e = rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0; 8]),
            &cfg(h + 1, ModelChoice::PerStep),
            &bounds,
            &mut Rng::new(0),
            &mut out,
        );
        assert!(matches!(e, Err(RolloutError::Shape { what: "out.dims.horizon", .. })));
        let e = rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0; 8]),
            &RolloutConfig { horizon: 0, ..cfg(h, ModelChoice::PerStep) },
            &bounds,
            &mut Rng::new(0),
            &mut out,
        );
        assert!(matches!(e, Err(RolloutError::Config { field: "horizon", .. })));
    }

    /// A tiny fitted 3-member ensemble (2 elites) on `S = 2`, `A = 1` and its data.
    fn tiny_ensemble() -> (Transitions, Ensemble) {
        use maple_dynamics::{DynamicsConfig, Silent, TrainingData, fit};
        let (s, a, n) = (2usize, 1usize, 300usize);
        let mut rng = Rng::new(0);
        let obs: Vec<f32> = (0..n * s).map(|_| rng.normal()).collect();
        let act: Vec<f32> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        let next: Vec<f32> = (0..n * s).map(|i| 0.9 * obs[i] + 0.3 * act[i / s]).collect();
        let t = Transitions {
            obs_dim: s,
            act_dim: a,
            rewards: (0..n).map(|i| obs[i * s]).collect(),
            observations: obs,
            actions: act,
            next_observations: next,
            terminals: vec![false; n],
            timeouts: vec![false; n],
            source_rows: (0..n).collect(),
        };
        let dcfg = DynamicsConfig {
            members: 3,
            elites: 2,
            hidden_units: 8,
            hidden_layers: 2,
            hidden_decay: vec![2.5e-5, 5e-5],
            max_epochs: Some(2),
            ..DynamicsConfig::default()
        };
        let (ens, _) =
            fit(&TrainingData::from_transitions(&t, false).unwrap(), &dcfg, &mut Silent).unwrap();
        (t, ens)
    }

    /// [`ModelSampling::Mean`] writes each row's member mean and draws nothing; the default
    /// samples around it.
    #[test]
    fn the_mean_sampling_reads_each_rows_member_mean_without_draws() {
        let (t, ens) = tiny_ensemble();
        let n = 6;
        let (obs, act) = (&t.observations[..n * 2], &t.actions[..n]);
        let members: Vec<usize> = (0..n).map(|r| r % 3).collect();
        let pred = ens.predict(obs, act, n).unwrap();
        let penalty = Penalty::MaxStdNorm { members: MemberSet::All };
        let step = |sampling, rng: &mut Rng| {
            let mut model = EnsembleModel::new(&ens, penalty).with_sampling(sampling);
            let (mut r, mut s2, mut u) = (vec![0.0; n], vec![0.0; n * 2], vec![0.0; n]);
            model.step(obs, act, &members, rng, &mut r, &mut s2, &mut u).unwrap();
            (r, s2)
        };
        let mut rng = Rng::new(3);
        let (r, next) = step(ModelSampling::Mean, &mut rng);
        assert_eq!(rng, Rng::new(3), "the mean draws nothing");
        for (row, &k) in members.iter().enumerate() {
            let m = &pred.member_mean(k)[row * 3..(row + 1) * 3];
            assert_eq!(r[row], m[0]);
            assert_eq!(next[row * 2..(row + 1) * 2], m[1..]);
        }
        let (rs, _) = step(ModelSampling::Sample, &mut rng);
        assert_ne!(rng, Rng::new(3));
        assert!(rs.iter().zip(&r).all(|(a, b)| a != b));
    }

    /// Windows of a real agent's rollout start from the states its extractors reach: window
    /// 1's policy and value states equal each GRU run from zero over window 0's
    /// `(s_t, a_{t−1}, r_{t−1})` ([`ContextSac::encoder`], the env pool's refresh path), for an
    /// agent reading the previous reward (`varibad`), whose `r_{t−1}` is the previous column's
    /// stored reward, across the window boundary too.
    #[test]
    fn later_windows_start_from_both_extractors_states() {
        use maple_agents::context_sac::ContextSacConfig;
        use maple_data::{Extractor, SequenceEncoder};
        let (s, a, hd, w) = (2usize, 1usize, 4usize, 3usize);
        let (t, ens) = tiny_ensemble();
        let mut acfg = ContextSacConfig::new(s, a);
        (acfg.rnn_hidden, acfg.actor_hidden, acfg.critic_hidden) = (hd, vec![8], vec![8]);
        acfg.reward_input = true;
        let agent = ContextSac::new(acfg, &mut Rng::new(1)).unwrap();
        let dims = PoolDims { hidden: hd, ..PoolDims::new(s, a, w) };
        let rows = 5;
        let mut st = RolloutStarts::new(dims, rows);
        Rng::new(2).fill_normal(&mut st.observations);
        st.last_rewards.fill(0.75);
        let cfg = RolloutConfig { window: Some(w), ..RolloutConfig::new(Task::HalfCheetah, 2 * w) };
        let mut out = SequenceBatch::new(dims, 2 * rows);
        let mut model = EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
        let bounds = RolloutBounds::from_transitions(&t);
        rollout(
            &mut ContextSacPolicy::new(&agent),
            &mut model,
            &st,
            &cfg,
            &bounds,
            &mut Rng::new(9),
            &mut out,
        )
        .unwrap();
        assert_eq!(out.rows, 2 * rows, "no start terminates");
        let inw = s + a + 1;
        for r in 0..rows {
            let first = 2 * r;
            // r_{t−1}: the start's, then each previous column's stored reward.
            assert_eq!(out.last_rewards[first * w], 0.75);
            for i in 1..2 * w {
                assert_eq!(out.last_rewards[first * w + i], out.rewards[first * w + i - 1]);
            }
            let mut x = vec![0.0f32; w * inw];
            for c in 0..w {
                let col = first * w + c;
                x[c * inw..c * inw + s].copy_from_slice(&out.observations[col * s..(col + 1) * s]);
                x[c * inw + s..c * inw + s + a]
                    .copy_from_slice(&out.last_actions[col * a..(col + 1) * a]);
                x[c * inw + s + a] = out.last_rewards[col];
            }
            for (which, stored) in
                [(Extractor::Policy, &out.policy_hidden), (Extractor::Value, &out.value_hidden)]
            {
                let mut enc = vec![0.0f32; w * hd];
                agent.encoder(which).encode(&x, &[w], 1, w, &mut enc);
                let want = &enc[(w - 1) * hd..];
                let got = &stored[(first + 1) * hd..(first + 2) * hd];
                assert!(
                    got.iter().zip(want).all(|(u, v)| (u - v).abs() < 1e-5),
                    "{which:?} row {r}: {got:?} vs {want:?}"
                );
                assert!(got.iter().any(|&v| v != 0.0));
                assert!(stored[first * hd..(first + 1) * hd].iter().all(|&v| v == 0.0));
            }
        }
    }

    /// The real path: a tiny fitted ensemble and a context SAC, 4100 rows (two acting chunks).
    #[test]
    fn ensemble_and_context_sac_rollout_is_consistent_and_deterministic() {
        use maple_agents::context_sac::ContextSacConfig;
        let (s, a) = (2usize, 1usize);
        let (t, ens) = tiny_ensemble();
        let mut acfg = ContextSacConfig::new(s, a);
        acfg.rnn_hidden = 4;
        acfg.actor_hidden = vec![8];
        acfg.critic_hidden = vec![8];
        let agent = ContextSac::new(acfg, &mut Rng::new(1)).unwrap();
        let h = 3;
        let dims = PoolDims { hidden: 4, ..PoolDims::new(s, a, h) };
        let rows = ACT_CHUNK_ROWS + 4;
        let mut st = RolloutStarts::new(dims, rows);
        let mut r = Rng::new(2);
        r.fill_normal(&mut st.observations);
        r.fill_normal(&mut st.policy_hidden);
        let cfg =
            RolloutConfig { task: Task::HalfCheetah, ..RolloutConfig::new(Task::HalfCheetah, h) };
        let bounds = RolloutBounds::from_transitions(&t);
        let go = |choice| {
            let mut out = SequenceBatch::new(dims, rows);
            let mut model =
                EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
            let stats = rollout(
                &mut ContextSacPolicy::new(&agent),
                &mut model,
                &st,
                &RolloutConfig { model_choice: choice, ..cfg },
                &bounds,
                &mut Rng::new(9),
                &mut out,
            )
            .unwrap();
            (out, stats)
        };
        let (out, stats) = go(ModelChoice::PerTrajectory);
        assert_eq!(stats.valid_steps, rows * h);
        assert!(stats.penalty_mean > 0.0 && stats.penalty_max <= cfg.penalty_clip);
        assert!(out.rewards.iter().chain(&out.next_observations).all(|x| x.is_finite()));
        assert!(out.actions.iter().all(|x| x.abs() <= 1.0));
        // Column i's next observation is column i+1's observation; last actions shift.
        for row in [0, rows - 1] {
            for i in 0..h - 1 {
                let (c, d) = (row * h + i, row * h + i + 1);
                assert_eq!(
                    out.next_observations[c * s..(c + 1) * s],
                    out.observations[d * s..(d + 1) * s]
                );
                assert_eq!(out.actions[c], out.last_actions[d]);
            }
        }
        assert_eq!(out.policy_hidden, st.policy_hidden);
        // Same seed, same windows; a per-step member changes them.
        let (again, _) = go(ModelChoice::PerTrajectory);
        assert_eq!(again.rewards, out.rewards);
        let (per_step, _) = go(ModelChoice::PerStep);
        assert_ne!(per_step.rewards, out.rewards);
        // With the penalty over the elites only the elites are predicted, plus any other
        // member a row is given: every member of the ensemble, one per row, runs through.
        let outsider = (0..3).find(|k| !ens.elites().contains(k)).unwrap();
        let mut given = st.clone();
        given.members =
            Some((0..rows).map(|r| if r % 2 == 0 { outsider } else { ens.elites()[0] }).collect());
        let mut model =
            EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::Elites });
        let mut o = SequenceBatch::new(dims, rows);
        let stats = rollout(
            &mut ContextSacPolicy::new(&agent),
            &mut model,
            &given,
            &cfg,
            &bounds,
            &mut Rng::new(9),
            &mut o,
        )
        .unwrap();
        assert_eq!(stats.valid_steps, rows * h);
        assert!(o.next_observations.iter().all(|x| x.is_finite()));
    }

    /// Timing at the reference sizes (hopper dims, 20 × 4 × 200 members, GRU 128, [256, 256],
    /// 50,000 starts × H = 10; `MAPLE_ROLLOUT_ROWS` overrides the starts). Ignored: it
    /// measures, it does not check; run with
    /// `cargo test -p maple-train --lib rollout_timing -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing"]
    fn rollout_timing_at_reference_sizes() {
        use maple_agents::context_sac::ContextSacConfig;
        use maple_dynamics::{DynamicsConfig, MemberSet, Silent, TrainingData, fit};
        let (s, a, n) = (11usize, 3usize, 2000usize);
        let mut rng = Rng::new(0);
        let obs: Vec<f32> = (0..n * s).map(|_| rng.normal()).collect();
        let act: Vec<f32> = (0..n * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        let next: Vec<f32> = obs.iter().map(|x| 0.9 * x).collect();
        let t = Transitions {
            obs_dim: s,
            act_dim: a,
            rewards: (0..n).map(|i| obs[i * s]).collect(),
            observations: obs,
            actions: act,
            next_observations: next,
            terminals: vec![false; n],
            timeouts: vec![false; n],
            source_rows: (0..n).collect(),
        };
        let t_fit = std::time::Instant::now();
        let dcfg = DynamicsConfig { max_epochs: Some(1), ..DynamicsConfig::default() };
        let (ens, _) =
            fit(&TrainingData::from_transitions(&t, false).unwrap(), &dcfg, &mut Silent).unwrap();
        println!("fit: {:.1} s", t_fit.elapsed().as_secs_f64());
        let agent = ContextSac::new(ContextSacConfig::new(s, a), &mut Rng::new(1)).unwrap();
        let h = 10;
        let dims = PoolDims::new(s, a, h);
        let rows: usize =
            std::env::var("MAPLE_ROLLOUT_ROWS").ok().and_then(|v| v.parse().ok()).unwrap_or(50_000);
        let mut st = RolloutStarts::new(dims, rows);
        let mut r = Rng::new(2);
        r.fill_normal(&mut st.observations);
        st.observations.iter_mut().step_by(s).for_each(|x| *x = 1.25 + 0.01 * *x);
        st.observations.iter_mut().skip(1).step_by(s).for_each(|x| *x *= 0.01);
        let cfg = RolloutConfig::new(Task::Hopper, h);
        let bounds = RolloutBounds::from_transitions(&t);
        let mut out = SequenceBatch::new(dims, rows);
        for k in 0..2 {
            let mut model =
                EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
            let t0 = std::time::Instant::now();
            let stats = rollout(
                &mut ContextSacPolicy::new(&agent),
                &mut model,
                &st,
                &cfg,
                &bounds,
                &mut Rng::new(9),
                &mut out,
            )
            .unwrap();
            println!(
                "run {k}: {rows} × 10 rollout in {:.2} s ({} valid steps)",
                t0.elapsed().as_secs_f64(),
                stats.valid_steps
            );
        }
    }

    #[test]
    fn bounds_from_data_widen_by_five_percent_and_to_100() {
        let t = Transitions {
            obs_dim: 2,
            act_dim: 1,
            observations: vec![0.0, -300.0, 1.0, 300.0],
            actions: vec![0.0, 0.0],
            next_observations: vec![0.5, 0.0, 0.2, 0.0],
            rewards: vec![-1.0, 3.0],
            terminals: vec![false; 2],
            timeouts: vec![false; 2],
            source_rows: vec![0, 1],
        };
        let b = RolloutBounds::from_transitions(&t);
        assert_eq!(b.state_min, [-100.0, -330.0]);
        assert_eq!(b.state_max, [100.0, 330.0]);
        assert_eq!((b.reward_min, b.reward_max), (-1.0, 3.0));
    }
}
