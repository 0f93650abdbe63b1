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
//! **Files.** `rollout.rs` the settings, the bounds and the loop ([`rollout`]); `policy.rs` and
//! `model.rs` the policy's and the model's interfaces (and the MAPLE agent and the fitted
//! ensemble behind them); `step.rs` one step's parts (the live rows' policy, member and model
//! step; each row's termination, penalty and clips); `windows.rs` the windows of rollouts
//! longer than the window.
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
//!     fn act_batch(&mut self, x: StepInput<'_>, _rng: &mut Rng, a: &mut [f32], nh: &mut [f32]) {
//!         a.fill(0.01); nh.copy_from_slice(x.hidden);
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

use maple_core::Rng;
use maple_data::{RolloutStarts, SequenceBatch, Transitions};
use maple_env::Task;
use maple_env::termination::Variant;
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

mod model;
mod policy;
mod step;
mod windows;

pub use model::{EnsembleModel, ModelSampling, RolloutModel};
pub use policy::{ACT_CHUNK_ROWS, ContextSacPolicy, RolloutPolicy, StepInput};
use step::{Compact, LiveStep, Rows, finish_row, reward_bounds};
use windows::{WindowLayout, keep_started_windows, open_windows, pad_last_windows, store_step};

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
    check_inputs(starts, cfg, bounds, out)?;
    let elites = model.elites().to_vec();
    if elites.is_empty() {
        return Err(RolloutError::Config {
            field: "model.elites",
            value: "[]".into(),
            why: "need at least one member",
        });
    }
    let dims = out.dims;
    let (n, h, s, a, d) = (starts.n, cfg.horizon, dims.obs_dim, dims.act_dim, dims.hidden);
    let (w, nw) = (cfg.window(), cfg.windows_per_rollout());
    // The value extractor's state is needed only where a later window starts.
    let dv = if nw > 1 { d } else { 0 };
    out.rows = n * nw;
    let layout = WindowLayout { n, w, nw };
    let mut rows = Rows::new(starts, s, a, d, dv);
    // The live rows once some have terminated, and their gathered inputs and outputs.
    let mut live: Vec<usize> = Vec::with_capacity(n);
    let mut c = Compact::default();
    let r_bounds = reward_bounds(cfg, bounds);
    let mut st = RolloutStats { rows: n, ..RolloutStats::default() };
    for i in 0..h {
        if i % w == 0 {
            open_windows(out, layout, i, &rows, starts, dv > 0);
        }
        // 1.–2. The policy and the model on the live rows.
        live.clear();
        live.extend((0..n).filter(|&r| rows.alive[r]));
        let step = LiveStep { i, starts, cfg, elites: &elites, dims: (s, a, d, dv) };
        if live.len() == n {
            step.all_rows(policy, model, rng, &mut rows)?;
        } else {
            step.live_rows(policy, model, rng, &live, &mut c, &mut rows)?;
        }
        // 3.–6. Each row's prediction finished and stored in its column.
        for r in 0..n {
            let next = &mut rows.next[r * s..(r + 1) * s];
            let row = finish_row(cfg, bounds, r_bounds, next, rows.rew[r], rows.pen[r]);
            store_step(out, layout.column(r, i), &mut rows, r, &row, &mut st);
        }
        rows.advance();
    }
    if nw > 1 {
        pad_last_windows(out, layout, h, &rows);
        out.rows = keep_started_windows(out, n * nw);
    }
    let v = st.valid_steps.max(1) as f64;
    st.penalty_mean /= v;
    st.reward_raw_mean /= v;
    st.reward_mean /= v;
    Ok(st)
}

/// The shapes [`rollout`] needs: the config valid, the starts', the bounds' and the output's
/// widths, and room in `out` for every start's windows.
fn check_inputs(
    starts: &RolloutStarts,
    cfg: &RolloutConfig,
    bounds: &RolloutBounds,
    out: &SequenceBatch,
) -> Result<(), RolloutError> {
    cfg.validate()?;
    let dims = out.dims;
    let (n, s, a, d) = (starts.n, dims.obs_dim, dims.act_dim, dims.hidden);
    let shape = |what, expected: usize, found: usize| {
        if expected == found { Ok(()) } else { Err(RolloutError::Shape { what, expected, found }) }
    };
    shape("out.dims.horizon", cfg.window(), dims.horizon)?;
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
    let need = n * cfg.windows_per_rollout();
    if out.capacity() < need {
        return Err(RolloutError::Shape {
            what: "out capacity (rows)",
            expected: need,
            found: out.capacity(),
        });
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests;
