//! Steps 1 (the actor's part) and 5 of the update: the actor at the current inputs, its
//! samples, and the actor loss back through the actor, the policy embedding and the policy GRU.

use super::ContextSac;
use super::Part;
use super::add_into;
use crate::sac_core;
use maple_data::Extractor;
use maple_nn::ParamArena;
use maple_nn::rows::{concat_parts, concat_rows, scatter_rows, split_halves};

impl ContextSac {
    /// The actor on `[z^π_t, s_t]` of every valid entry (cache `actor` and `actor_in` kept for
    /// the actor's backward), split into `mean` / `log_std`.
    pub(super) fn actor_forward_current(&mut self) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        concat_parts(&[(&sc.zp, e), (&sc.obs_c, s)], n, &mut sc.actor_in);
        let out = self.nets.actor.forward(
            &self.policy.data,
            &sc.actor_in[..n * (e + s)],
            n,
            &mut self.caches.actor,
        );
        split_halves(out, a, n, &mut sc.mean, &mut sc.log_std);
    }

    /// Samples from the actor outputs of the valid entries (`next`: `(mean_n, log_std_n)` with
    /// the next-state noise into `(a_next, logp_next)`; else `(mean, log_std)` with the
    /// current-state noise into `(a_pi, logp)`, the head cache keeping what backward needs).
    /// Needs [`Self::forward_extractors`] (and [`Self::actor_forward_next`] for `next`).
    pub(super) fn policy_sample(&mut self, next: bool) {
        let a = self.cfg.act_dim;
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let (mean, log_std, eps, act, logp) = if next {
            (&sc.mean_n, &sc.log_std_n, &sc.eps_next_c, &mut sc.a_next, &mut sc.logp_next)
        } else {
            (&sc.mean, &sc.log_std, &sc.eps_pi_c, &mut sc.a_pi, &mut sc.logp)
        };
        self.head.sample(
            &mean[..n * a],
            &log_std[..n * a],
            &eps[..n * a],
            n,
            &mut act[..n * a],
            &mut logp[..n],
            &mut self.caches.head,
        );
    }

    /// Step 5 with the optimisers: [`Self::actor_backward`], then Adam on the actor and (unless
    /// frozen) the policy extractor. Returns the actor loss.
    pub(super) fn actor_step(&mut self) -> f32 {
        let actor_loss = self.actor_backward();
        self.timed(Part::Optimisers, Self::policy_optimiser_step);
        actor_loss
    }

    /// Step 5 without the optimiser (needs [`Self::policy_sample`]'s current-state sample still
    /// in the caches): zeroes the policy gradients and accumulates the actor loss's gradient
    /// through the actor, VariBAD-MAPLE's policy auxiliary loss, and (unless frozen) the policy
    /// embedding and GRU. Returns the actor loss.
    pub(super) fn actor_backward(&mut self) -> f32 {
        let loss = self.timed(Part::ActorBackward, Self::actor_head_backward);
        let through = self.timed(Part::ActorBackward, Self::actor_mlp_backward);
        if self.vae.is_some() {
            self.timed(Part::Vae, |ag| ag.policy_vae_backward(through));
        }
        if !self.policy_extractor_frozen() {
            self.timed(Part::PolicyExtractorBackward, Self::policy_extractor_backward);
        }
        loss
    }

    /// Whether the actor loss leaves the policy extractor alone (frozen, or no context).
    fn policy_extractor_frozen(&self) -> bool {
        self.cfg.freeze_policy_extractor || !self.cfg.context
    }

    /// Both critics on the actor's actions `ã` (the just-updated critics, `z^v` from step 1
    /// detached), the loss's gradient at `ã` and `log π`, and through the tanh-Gaussian head
    /// into the actor's output gradient `dout`. Returns the actor loss.
    fn actor_head_backward(&mut self) -> f32 {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let w = e + s + a;
        let alpha = self.alpha();
        self.critics_at_policy_actions();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let inv = 1.0 / sc.n_valid as f32;
        let mut loss = 0.0f64;
        {
            let [dq0, dq1] = &mut sc.dq;
            sac_core::actor_min_q_gradients(
                alpha,
                &sc.logp[..n],
                &sc.q[0][..n],
                &sc.q[1][..n],
                inv,
                &mut dq0[..n],
                &mut dq1[..n],
                &mut sc.dlogp[..n],
                |t| loss += t as f64,
            );
        }
        {
            let [c0, c1] = &mut self.caches.q;
            let [dq0, dq1] = &sc.dq;
            let [dc0, dc1] = &mut sc.dcin;
            let (nets, vp) = (&self.nets, &self.value.data);
            maple_nn::parallel::join(
                || nets.q[0].backward_input_only(vp, &dq0[..n], c0, &mut dc0[..n * w]),
                || nets.q[1].backward_input_only(vp, &dq1[..n], c1, &mut dc1[..n * w]),
            );
        }
        for i in 0..n {
            for k in 0..a {
                let c = i * w + e + s + k;
                sc.da[i * a + k] = sc.dcin[0][c] + sc.dcin[1][c];
            }
        }
        self.head.backward(
            Some(&sc.da[..n * a]),
            Some(&sc.dlogp[..n]),
            &self.caches.head,
            &mut sc.dmean[..n * a],
            &mut sc.dlog_std[..n * a],
        );
        concat_rows(&sc.dmean[..n * a], a, &sc.dlog_std[..n * a], a, n, &mut sc.dout);
        (loss / sc.n_valid as f64) as f32
    }

    /// Both critics (just updated) on `[z^v, s, ã]` of the valid entries into `sc.q`, `z^v`
    /// from step 1 (pre-critic-update) detached; the two in parallel.
    fn critics_at_policy_actions(&mut self) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        concat_parts(&[(&sc.zv, e), (&sc.obs_c, s), (&sc.a_pi, a)], n, &mut sc.critic_in);
        let cin = &sc.critic_in[..n * (e + s + a)];
        let [c0, c1] = &mut self.caches.q;
        let [q0, q1] = &mut sc.q;
        let (nets, vp) = (&self.nets, &self.value.data);
        maple_nn::parallel::join(
            || q0[..n].copy_from_slice(nets.q[0].forward(vp, cin, n, c0)),
            || q1[..n].copy_from_slice(nets.q[1].forward(vp, cin, n, c1)),
        );
    }

    /// The actor MLP's backward from `dout` into the zeroed policy gradients; when the actor's
    /// gradient at its context goes on into the extractor, that gradient into `dz`. Returns
    /// whether it does.
    fn actor_mlp_backward(&mut self) -> bool {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let frozen = self.policy_extractor_frozen();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        self.policy.zero_grad();
        let (p, g) = self.policy.split();
        // The actor's gradient at the context it read goes on into the extractor unless the
        // extractor is frozen or learns from the auxiliary loss alone (`VaeOnly`).
        let through = !frozen && self.vae.as_ref().is_none_or(|v| v.policy.shared());
        let dain = if through { Some(&mut sc.dain[..n * (e + s)]) } else { None };
        self.nets.actor.backward(
            p,
            g,
            &sc.actor_in[..n * (e + s)],
            &sc.dout[..n * 2 * a],
            &mut self.caches.actor,
            dain,
        );
        if through {
            for i in 0..n {
                sc.dz[i * e..(i + 1) * e].copy_from_slice(&sc.dain[i * (e + s)..i * (e + s) + e]);
            }
        }
        through
    }

    /// VariBAD-MAPLE: the policy extractor's reconstruction + KL term joins the actor loss
    /// (with the extractor frozen, only its head and decoder learn from it); the actor's
    /// gradient at its context goes on through it, and the head's `∂/∂μ` is then the
    /// embedding's whole output gradient.
    fn policy_vae_backward(&mut self, through: bool) {
        let e = self.cfg.context_width();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        if let Some(v) = self.vae.as_mut() {
            let rl = through.then_some(&sc.dz[..n * e]);
            v.last_policy = v.policy.loss_and_backward(&sc.vae_inputs(Extractor::Policy), rl);
        }
    }

    /// The policy embedding's and the policy GRU's backward from the context gradient (the
    /// auxiliary head's `∂/∂μ` and `∂/∂h` with VariBAD-MAPLE).
    fn policy_extractor_backward(&mut self) {
        let hd = self.cfg.rnn_hidden;
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let (p, g) = self.policy.split();
        let e = self.cfg.embed_dim;
        let dz = match &self.vae {
            Some(v) => &v.policy.d_mu[..n * e],
            None => &sc.dz[..n * e],
        };
        self.nets.p_emb.backward(
            p,
            g,
            &sc.yc_p[..n * hd],
            dz,
            &mut self.caches.p_emb,
            Some(&mut sc.dh_c[..n * hd]),
        );
        if let Some(v) = &self.vae {
            add_into(&mut sc.dh_c[..n * hd], &v.policy.d_h);
        }
        let nt = self.caches.p_gru.batch() * self.caches.p_gru.steps();
        scatter_rows(&sc.dh_c, &sc.vidx, hd, &mut sc.dh[..nt * hd]);
        self.nets.p_gru.backward(
            p,
            g,
            &sc.x[..nt * self.cfg.extractor_in()],
            &sc.dh[..nt * hd],
            None,
            &mut self.caches.p_gru,
            None,
            None,
        );
    }

    /// Adam on the actor and (unless frozen) the policy extractor, and on the policy side's
    /// auxiliary head and decoder.
    fn policy_optimiser_step(&mut self) {
        let k = self.nets.actor_start;
        let ParamArena { data, grad, .. } = &mut self.policy;
        if self.cfg.context && !self.cfg.freeze_policy_extractor {
            self.extractor_opt.step(&mut data[..k], &grad[..k]);
        }
        self.actor_opt.step(&mut data[k..], &grad[k..]);
        if let Some(v) = self.vae.as_mut() {
            v.policy.step();
        }
    }
}
