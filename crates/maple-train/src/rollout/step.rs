//! One rollout step's parts: the starts' state, the live rows' step (policy, member, model)
//! and each row's prediction finished (termination, penalty, clips).

use maple_core::Rng;
use maple_data::RolloutStarts;
use maple_env::termination::terminated;
use maple_nn::rows::{gather_rows, put_rows};

use super::{
    ModelChoice, RewardClip, RolloutBounds, RolloutConfig, RolloutError, RolloutModel,
    RolloutPolicy, RolloutStats, StepInput,
};

/// The live rows' inputs and outputs of one step, gathered (see [`rollout`](super::rollout)).
#[derive(Default)]
pub(super) struct Compact {
    pub(super) obs: Vec<f32>,
    pub(super) last: Vec<f32>,
    pub(super) last_r: Vec<f32>,
    pub(super) hid: Vec<f32>,
    pub(super) act: Vec<f32>,
    pub(super) new_hid: Vec<f32>,
    pub(super) vhid: Vec<f32>,
    pub(super) new_vhid: Vec<f32>,
    pub(super) members: Vec<usize>,
    pub(super) rew: Vec<f32>,
    pub(super) next: Vec<f32>,
    pub(super) pen: Vec<f32>,
}

impl Compact {
    /// Sizes every buffer for `k` rows (they only shrink after the first resize); the value
    /// states only when they are tracked (`dv = d`, else 0).
    pub(super) fn resize(&mut self, k: usize, s: usize, a: usize, d: usize, dv: usize) {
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

/// Every start's state during a rollout (`n` rows): the policy's inputs, its and the model's
/// outputs of the current step, and which rows are still alive.
pub(super) struct Rows {
    pub(super) obs: Vec<f32>,
    pub(super) last: Vec<f32>,
    /// The previous step's stored reward, `r_{t−1}` of the extractors that read it.
    pub(super) last_r: Vec<f32>,
    pub(super) hid: Vec<f32>,
    pub(super) new_hid: Vec<f32>,
    pub(super) vhid: Vec<f32>,
    pub(super) new_vhid: Vec<f32>,
    pub(super) act: Vec<f32>,
    pub(super) rew: Vec<f32>,
    pub(super) next: Vec<f32>,
    pub(super) pen: Vec<f32>,
    pub(super) members: Vec<usize>,
    pub(super) alive: Vec<bool>,
}

impl Rows {
    /// The starts' state; the value states only when tracked (`dv = d`, else none).
    pub(super) fn new(starts: &RolloutStarts, s: usize, a: usize, d: usize, dv: usize) -> Self {
        let n = starts.n;
        Rows {
            obs: starts.observations.clone(),
            last: starts.last_actions.clone(),
            last_r: starts.last_rewards.clone(),
            hid: starts.policy_hidden.clone(),
            new_hid: vec![0.0; n * d],
            vhid: if dv > 0 { starts.value_hidden.clone() } else { Vec::new() },
            new_vhid: vec![0.0; n * dv],
            act: vec![0.0; n * a],
            rew: vec![0.0; n],
            next: vec![0.0; n * s],
            pen: vec![0.0; n],
            members: vec![0; n],
            alive: vec![true; n],
        }
    }

    /// Moves to the next step: `s ← s′`, `a_{t−1} ← a`, the new hidden states.
    pub(super) fn advance(&mut self) {
        std::mem::swap(&mut self.obs, &mut self.next);
        self.last.copy_from_slice(&self.act);
        std::mem::swap(&mut self.hid, &mut self.new_hid);
        std::mem::swap(&mut self.vhid, &mut self.new_vhid);
    }
}

/// What MAPLE's step makes of one row's prediction (steps 3–5 of the module docs).
pub(super) struct RowStep {
    /// The clipped penalty `U`.
    pub(super) u: f32,
    /// The stored reward `r̃`.
    pub(super) penalised: f32,
    /// Terminated (on the unclipped `s′`).
    pub(super) done: bool,
    /// Some dimension of the unclipped `s′` outside `(−100, 100)` or not finite.
    pub(super) out_of_bound: bool,
    /// Dimensions of `s′` the state clip changed.
    pub(super) clipped: usize,
}

/// Steps 3–5 for one row: termination on the unclipped `next`, `U ← min(U, clip)` (NaN:
/// `clip`), the reward penalised and clipped to `r_bounds` per [`RewardClip`] (NaN:
/// `max(r_lo, −1e6)`), `next` clipped to the state bounds in place (NaN: 0).
pub(super) fn finish_row(
    cfg: &RolloutConfig,
    bounds: &RolloutBounds,
    (r_lo, r_hi): (f32, f32),
    next: &mut [f32],
    raw: f32,
    pen: f32,
) -> RowStep {
    let done = terminated(cfg.task, cfg.termination, next);
    let out_of_bound = next.iter().any(|x| !x.is_finite() || x.abs() >= 100.0);
    let (lam, clip) = (cfg.lambda, cfg.penalty_clip);
    let u = pen.clamp(0.0, clip);
    let u = if u.is_nan() { clip } else { u };
    let penalised = match cfg.reward_clip {
        RewardClip::Polixir => raw.clamp(r_lo, r_hi) - lam * u,
        _ => (raw - lam * u).clamp(r_lo, r_hi),
    };
    let penalised = if penalised.is_nan() { r_lo.max(-1e6) } else { penalised };
    let mut clipped = 0;
    for (j, x) in next.iter_mut().enumerate() {
        let c = if x.is_nan() { 0.0 } else { x.clamp(bounds.state_min[j], bounds.state_max[j]) };
        clipped += usize::from(c != *x);
        *x = c;
    }
    RowStep { u, penalised, done, out_of_bound, clipped }
}

/// The reward clip's bounds `(r_lo, r_hi)` ([`RewardClip`]).
pub(super) fn reward_bounds(cfg: &RolloutConfig, bounds: &RolloutBounds) -> (f32, f32) {
    let (lam, clip) = (cfg.lambda, cfg.penalty_clip);
    match cfg.reward_clip {
        RewardClip::None => (f32::NEG_INFINITY, f32::INFINITY),
        RewardClip::Official { lower_scale } => {
            (bounds.reward_min - clip * lam * lower_scale, bounds.reward_max)
        }
        RewardClip::Polixir => (bounds.reward_min - clip * lam, bounds.reward_max),
    }
}

/// Steps 1–2 of step `i`: the policy's actions (and the value extractor's step), each live
/// row's member, and the model's `(r, s′, U)`.
pub(super) struct LiveStep<'a> {
    pub(super) i: usize,
    pub(super) starts: &'a RolloutStarts,
    pub(super) cfg: &'a RolloutConfig,
    pub(super) elites: &'a [usize],
    /// `(S, A, hidden, tracked value hidden: hidden or 0)`.
    pub(super) dims: (usize, usize, usize, usize),
}

impl LiveStep<'_> {
    /// Row `r`'s member for this step: the given one or a uniformly random elite at step 0;
    /// a fresh elite every step with [`ModelChoice::PerStep`] (unless given).
    pub(super) fn choose_member(&self, r: usize, members: &mut [usize], rng: &mut Rng) {
        match (self.i, &self.starts.members) {
            (0, Some(given)) => members[r] = given[r],
            (_, Some(_)) => {}
            (0, None) => members[r] = self.elites[rng.below(self.elites.len())],
            (_, None) if self.cfg.model_choice == ModelChoice::PerStep => {
                members[r] = self.elites[rng.below(self.elites.len())];
            }
            _ => {}
        }
    }

    /// Every row alive: the policy and the model on `rows` in place.
    pub(super) fn all_rows(
        &self,
        policy: &mut impl RolloutPolicy,
        model: &mut impl RolloutModel,
        rng: &mut Rng,
        rows: &mut Rows,
    ) -> Result<(), RolloutError> {
        let n = rows.alive.len();
        let Rows { obs, last, last_r, hid, new_hid, vhid, new_vhid, act, .. } = rows;
        let input = StepInput { obs, last_action: last, last_reward: last_r, hidden: hid, n };
        policy.act_batch(input, rng, act, new_hid);
        if self.dims.3 > 0 {
            policy.value_step(StepInput { hidden: vhid, ..input }, new_vhid);
        }
        for r in 0..n {
            self.choose_member(r, &mut rows.members, rng);
        }
        let Rows { obs, act, members, rew, next, pen, .. } = rows;
        model.step(obs, act, members, rng, rew, next, pen)
    }

    /// Some rows terminated: the live rows gathered into `c`, stepped, and put back; the
    /// terminated rows stand still (`s′ = s`, `a = 0`, `r = 0`, `U = 0`, all masked).
    pub(super) fn live_rows(
        &self,
        policy: &mut impl RolloutPolicy,
        model: &mut impl RolloutModel,
        rng: &mut Rng,
        live: &[usize],
        c: &mut Compact,
        rows: &mut Rows,
    ) -> Result<(), RolloutError> {
        let (s, a, d, dv) = self.dims;
        let k = live.len();
        c.resize(k, s, a, d, dv);
        gather_rows(&rows.obs, live, s, &mut c.obs);
        gather_rows(&rows.last, live, a, &mut c.last);
        gather_rows(&rows.last_r, live, 1, &mut c.last_r);
        gather_rows(&rows.hid, live, d, &mut c.hid);
        if dv > 0 {
            gather_rows(&rows.vhid, live, d, &mut c.vhid);
        }
        if k > 0 {
            let input = StepInput {
                obs: &c.obs,
                last_action: &c.last,
                last_reward: &c.last_r,
                hidden: &c.hid,
                n: k,
            };
            policy.act_batch(input, rng, &mut c.act, &mut c.new_hid);
            if dv > 0 {
                policy.value_step(StepInput { hidden: &c.vhid, ..input }, &mut c.new_vhid);
            }
            for (j, &r) in live.iter().enumerate() {
                self.choose_member(r, &mut rows.members, rng);
                c.members[j] = rows.members[r];
            }
            model.step(&c.obs, &c.act, &c.members, rng, &mut c.rew, &mut c.next, &mut c.pen)?;
        }
        rows.act.fill(0.0);
        rows.rew.fill(0.0);
        rows.pen.fill(0.0);
        rows.next.copy_from_slice(&rows.obs);
        rows.new_hid.copy_from_slice(&rows.hid);
        rows.new_vhid.copy_from_slice(&rows.vhid);
        put_rows(&c.act, live, a, &mut rows.act);
        put_rows(&c.new_hid, live, d, &mut rows.new_hid);
        if dv > 0 {
            put_rows(&c.new_vhid, live, d, &mut rows.new_vhid);
        }
        put_rows(&c.next, live, s, &mut rows.next);
        put_rows(&c.rew, live, 1, &mut rows.rew);
        put_rows(&c.pen, live, 1, &mut rows.pen);
        Ok(())
    }
}

impl RolloutStats {
    /// Counts one valid entry: its clipped penalty, raw and stored rewards, clipped state
    /// dimensions and termination.
    pub(super) fn add(&mut self, row: &RowStep, raw: f32) {
        self.valid_steps += 1;
        self.penalty_mean += row.u as f64;
        self.penalty_max = self.penalty_max.max(row.u);
        self.reward_raw_mean += raw as f64;
        self.reward_mean += row.penalised as f64;
        self.state_clipped += row.clipped;
        if row.done {
            self.terminated += 1;
            self.bound_cut += usize::from(row.out_of_bound);
        }
    }
}
