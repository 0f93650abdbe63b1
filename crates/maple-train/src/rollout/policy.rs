//! The rollout engine's view of an agent: a batched stochastic policy with a recurrent state.

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;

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
    /// rollouts stored in several windows ([`RolloutConfig::window`](super::RolloutConfig::window)), whose later windows start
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
