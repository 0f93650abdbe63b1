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
mod tests;
