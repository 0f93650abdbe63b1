//! The rollout engine's view of an agent: a batched stochastic policy with a recurrent state.

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;

/// One step's inputs for `n` rows: what an extractor reads, `(s_t, a_{t−1}, r_{t−1})`, and the
/// recurrent state it starts from.
#[derive(Clone, Copy, Debug)]
pub struct StepInput<'a> {
    /// `s_t`, `[n, S]`.
    pub obs: &'a [f32],
    /// `a_{t−1}`, `[n, A]`.
    pub last_action: &'a [f32],
    /// `r_{t−1}`, `[n]`.
    pub last_reward: &'a [f32],
    /// The recurrent state before the step, `[n, Hd]`.
    pub hidden: &'a [f32],
    /// Rows.
    pub n: usize,
}

impl<'a> StepInput<'a> {
    /// Rows `r0..r1` of `self` (`s`, `a`, `d`: the widths of obs, action and state).
    pub fn rows(&self, r0: usize, r1: usize, (s, a, d): (usize, usize, usize)) -> StepInput<'a> {
        StepInput {
            obs: &self.obs[r0 * s..r1 * s],
            last_action: &self.last_action[r0 * a..r1 * a],
            last_reward: &self.last_reward[r0..r1],
            hidden: &self.hidden[r0 * d..r1 * d],
            n: r1 - r0,
        }
    }
}

/// A batched stochastic policy with a recurrent state (the rollout engine's view of an agent).
pub trait RolloutPolicy {
    /// For the rows of `input`: write a sampled action into `action[n, A]` and the new state
    /// into `new_hidden[n, Hd]`. All randomness from `rng`.
    fn act_batch(
        &mut self,
        input: StepInput<'_>,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    );

    /// For the rows of `input` (its `hidden` the value extractor's state): step the value
    /// extractor's recurrent state into `new_hidden[n, Hd]`. Called only for rollouts stored in
    /// several windows ([`RolloutConfig::window`](super::RolloutConfig::window)), whose later
    /// windows start from the state it reaches. The default, for policies without a value
    /// extractor, keeps the state as it is.
    fn value_step(&mut self, input: StepInput<'_>, new_hidden: &mut [f32]) {
        new_hidden.copy_from_slice(input.hidden);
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
        input: StepInput<'_>,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let c = self.agent.config();
        let (s, a, d) = (c.obs_dim, c.act_dim, c.rnn_hidden);
        let mut r0 = 0;
        while r0 < input.n {
            let r1 = r0 + ACT_CHUNK_ROWS.min(input.n - r0);
            let x = input.rows(r0, r1, (s, a, d));
            self.agent.act_into(
                x.obs,
                x.last_action,
                x.last_reward,
                x.hidden,
                x.n,
                false,
                rng,
                &mut self.scratch,
                &mut action[r0 * a..r1 * a],
                &mut new_hidden[r0 * d..r1 * d],
            );
            r0 = r1;
        }
    }

    fn value_step(&mut self, x: StepInput<'_>, new_hidden: &mut [f32]) {
        let sc = &mut self.scratch;
        let (o, l, r) = (x.obs, x.last_action, x.last_reward);
        self.agent.value_step_into(o, l, r, x.hidden, x.n, sc, new_hidden);
    }
}
