//! One update of the context-aware SAC, in the order of the module docs: the batch's checks,
//! the noise, and the steps (the extractors in `extractors.rs`, the target and critics in
//! `critic.rs`, the actor in `actor.rs`), each timed by [`ContextSac::timed`] while profiling.

use super::ContextSac;
use super::ContextSacError;
use super::Part;
use super::PolicyInput;
use super::VaeLosses;
use crate::sac_core;
use crate::sac_core::UpdateOrder;
use maple_core::Rng;
use maple_data::SequenceBatch;
use maple_nn::ParamArena;

/// What one update measured (CleanRL-style names in the comments).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContextSacMetrics {
    /// `losses/qf1_loss`: `Σ_valid (Q1 − y)² / N_valid`.
    pub qf1_loss: f32,
    /// `losses/qf2_loss`.
    pub qf2_loss: f32,
    /// `losses/qf1_values`: masked mean of `Q1(z^v, s, a)`.
    pub q1_mean: f32,
    /// Masked mean of the (clipped) target `y`.
    pub target_q_mean: f32,
    /// Share of the valid entries whose target was raised to the lower bound of
    /// `q_target_bounds` (0 without bounds).
    pub target_clipped_low: f32,
    /// Share whose target was lowered to the upper bound.
    pub target_clipped_high: f32,
    /// `losses/actor_loss`.
    pub actor_loss: f32,
    /// `losses/alpha` after the update.
    pub alpha: f32,
    /// `losses/alpha_loss`.
    pub alpha_loss: f32,
    /// Masked mean of `−log π(ã|z^π, s)`.
    pub entropy: f32,
    /// Valid `(row, t)` entries in the batch.
    pub valid: usize,
    /// VariBAD-MAPLE's auxiliary losses, the mean of the two extractors' (`None` without
    /// [`ContextSacConfig::vae`](super::ContextSacConfig::vae)).
    pub vae: Option<VaeLosses>,
}

impl ContextSac {
    /// One update on `batch` (see the module docs). Draws, from `rng`, `rows·H·A` normals for
    /// the next-state actions, then `rows·H·A` for the current-state actions; with the
    /// auxiliary task then `rows·H·E` for the value extractor's posterior sample and as many
    /// for the policy extractor's, and with [`PolicyInput::Sample`] then `rows·E` for the value
    /// side's extra-step samples and as many for the policy side's.
    pub fn update(
        &mut self,
        batch: &SequenceBatch,
        rng: &mut Rng,
    ) -> Result<ContextSacMetrics, ContextSacError> {
        self.check_batch(batch)?;
        let n = batch.rows * batch.dims.horizon * self.cfg.act_dim;
        rng.fill_normal(&mut self.sc.eps_next[..n]);
        rng.fill_normal(&mut self.sc.eps_pi[..n]);
        if let Some(v) = self.vae.as_mut() {
            // Then `rows·H·E` for the value extractor's posterior sample, and as many for the
            // policy extractor's.
            let k = batch.rows * batch.dims.horizon * self.cfg.embed_dim;
            rng.fill_normal(&mut v.value.eps[..k]);
            rng.fill_normal(&mut v.policy.eps[..k]);
            if self.cfg.vae.as_ref().is_some_and(|c| c.policy_input == PolicyInput::Sample) {
                let k = batch.rows * self.cfg.embed_dim;
                rng.fill_normal(&mut v.value.eps_extra[..k]);
                rng.fill_normal(&mut v.policy.eps_extra[..k]);
            }
        }
        Ok(self.update_with_noise(batch))
    }

    /// The update with the noise already in `sc.eps_next` / `sc.eps_pi`.
    pub(super) fn update_with_noise(&mut self, batch: &SequenceBatch) -> ContextSacMetrics {
        // 1. Context: both extractors over the window, the actor at the current inputs.
        self.forward_extractors(batch);
        // 2. Target y (stop-gradient).
        let (target_q_mean, target_clipped_low, target_clipped_high) =
            self.timed(Part::Target, Self::compute_target);
        // 3. Critics + value extractor.
        let (qf1_loss, qf2_loss, q1_mean) = self.critic_backward();
        self.timed(Part::Optimisers, Self::value_optimiser_step);
        // 4./5. Temperature and actor (+ policy extractor) on one fresh sample ã, in the
        // configured order.
        self.timed(Part::ActorForward, |ag| ag.policy_sample(false));
        let (actor_loss, (alpha_loss, mean_logp)) = match self.cfg.update_order {
            UpdateOrder::CriticAlphaActor => {
                let alpha = self.timed(Part::ActorForward, Self::alpha_step);
                (self.actor_step(), alpha)
            }
            UpdateOrder::CriticActorAlpha => {
                let actor_loss = self.actor_step();
                (actor_loss, self.timed(Part::ActorForward, Self::alpha_step))
            }
        };
        // 6. Polyak averaging of the target critics.
        self.timed(Part::Optimisers, Self::polyak_targets);
        self.profiler.count_update();
        self.updates += 1;
        ContextSacMetrics {
            qf1_loss,
            qf2_loss,
            q1_mean,
            target_q_mean,
            target_clipped_low,
            target_clipped_high,
            actor_loss,
            alpha: self.alpha(),
            alpha_loss,
            entropy: -mean_logp,
            valid: self.sc.n_valid,
            vae: self.vae.as_ref().map(|v| v.last_policy.mean_with(&v.last_value)),
        }
    }

    fn check_batch(&self, batch: &SequenceBatch) -> Result<(), ContextSacError> {
        let bad = |what: &'static str, reason: String| Err(ContextSacError::Batch { what, reason });
        let d = batch.dims;
        let c = &self.cfg;
        if d.obs_dim != c.obs_dim || d.act_dim != c.act_dim || d.hidden != c.rnn_hidden {
            return bad(
                "dims",
                format!(
                    "batch has S={} A={} hidden={}, agent S={} A={} hidden={}",
                    d.obs_dim, d.act_dim, d.hidden, c.obs_dim, c.act_dim, c.rnn_hidden
                ),
            );
        }
        if d.horizon == 0 || d.horizon > c.horizon {
            return bad(
                "horizon",
                format!("{} columns, agent built for 1..={}", d.horizon, c.horizon),
            );
        }
        if batch.rows == 0 || batch.rows > c.batch_rows {
            return bad(
                "rows",
                format!("{} rows, agent built for 1..={}", batch.rows, c.batch_rows),
            );
        }
        batch
            .check_shapes()
            .map_err(|e| ContextSacError::Batch { what: "shapes", reason: e.to_string() })?;
        let h = d.horizon;
        for r in 0..batch.rows {
            let v = &batch.valid[r * h..(r + 1) * h];
            if v.windows(2).any(|w| w[1] > 0.0 && w[0] <= 0.0) {
                return bad("valid", format!("row {r}: mask {v:?} is not a prefix (1…1 0…0)"));
            }
        }
        if batch.valid_count() == 0 {
            return bad("valid", "no valid entry".into());
        }
        Ok(())
    }

    /// Adam on the value side (extractor and both critics) and on its auxiliary head and
    /// decoder.
    fn value_optimiser_step(&mut self) {
        let ParamArena { data, grad, .. } = &mut self.value;
        self.value_opt.step(data, grad);
        if let Some(v) = self.vae.as_mut() {
            v.value.step();
        }
    }

    /// Step 4: the temperature update on the sample `ã` of the batch states that
    /// [`Self::policy_sample`] (with the current-state noise) left in scratch. Returns
    /// `(α loss, mean log π)` over the valid entries.
    fn alpha_step(&mut self) -> (f32, f32) {
        let sc = &self.sc;
        let n = sc.vidx.len();
        let mean_logp = sc.logp[..n].iter().map(|&l| l as f64).sum::<f64>() / sc.n_valid as f64;
        let alpha_loss = sac_core::temperature_step(
            &mut self.log_alpha,
            &mut self.alpha_opt,
            mean_logp,
            self.cfg.target_entropy,
            self.cfg.auto_alpha,
        );
        (alpha_loss, mean_logp as f32)
    }

    /// Step 6: Polyak averaging of the target critics (the extractor part of `target` is
    /// unused).
    fn polyak_targets(&mut self) {
        let c = self.nets.critic_start;
        sac_core::polyak_targets(&mut self.target.data[c..], &self.value.data[c..], self.cfg.tau);
    }
}
