//! Steps 2 and 3 of the update: the clipped Bellman target from the target critics, and the
//! critics' loss back through the value extractor.

use super::ContextSac;
use super::Part;
use super::add_into;
use super::bits_eq;
use crate::sac_core;
use maple_data::Extractor;
use maple_nn::rows::{concat_parts, scatter_rows};
use maple_nn::{MlpCache, ParamArena};

impl ContextSac {
    /// The actor's `(μ, log σ)` at `[z^π_{t+1}, s′_t]` of every valid entry into `mean_n` /
    /// `log_std_n`. Inside a row's valid prefix that input is usually the next column's
    /// current input (`z^π_{t+1}` is the embedding of the same GRU output, and `s′_t = s_{t+1}`
    /// in rollout windows and real chunks); where it is bitwise equal the current output is
    /// reused, and only the others (each row's last valid column at least) run the actor.
    pub(super) fn actor_forward_next(&mut self) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        sc.extra.clear();
        for i in 0..n {
            let same = i + 1 < n
                && sc.vidx[i + 1] == sc.vidx[i] + 1
                && bits_eq(&sc.next_c[i * s..(i + 1) * s], &sc.obs_c[(i + 1) * s..(i + 2) * s])
                && bits_eq(&sc.zpn[i * e..(i + 1) * e], &sc.zp[(i + 1) * e..(i + 2) * e]);
            if same {
                sc.mean_n[i * a..(i + 1) * a].copy_from_slice(&sc.mean[(i + 1) * a..(i + 2) * a]);
                sc.log_std_n[i * a..(i + 1) * a]
                    .copy_from_slice(&sc.log_std[(i + 1) * a..(i + 2) * a]);
            } else {
                sc.extra.push(i);
            }
        }
        let k = sc.extra.len();
        if k == 0 {
            return;
        }
        for (j, &i) in sc.extra.iter().enumerate() {
            let row = &mut sc.actor_in_x[j * (e + s)..(j + 1) * (e + s)];
            row[..e].copy_from_slice(&sc.zpn[i * e..(i + 1) * e]);
            row[e..].copy_from_slice(&sc.next_c[i * s..(i + 1) * s]);
        }
        let out = self.nets.actor.forward(
            &self.policy.data,
            &sc.actor_in_x[..k * (e + s)],
            k,
            &mut self.caches.actor_next,
        );
        for (j, &i) in sc.extra.iter().enumerate() {
            let o = &out[j * 2 * a..(j + 1) * 2 * a];
            sc.mean_n[i * a..(i + 1) * a].copy_from_slice(&o[..a]);
            sc.log_std_n[i * a..(i + 1) * a].copy_from_slice(&o[a..]);
        }
    }

    /// Step 2: the clipped Bellman target of the valid entries into `sc.y` (needs
    /// [`Self::forward_extractors`]). Returns its mean and the shares of entries clipped up to
    /// the lower bound and down to the upper bound.
    pub(super) fn compute_target(&mut self) -> (f32, f32, f32) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        self.actor_forward_next();
        self.policy_sample(true);
        let alpha = self.alpha();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let w = e + s + a;
        concat_parts(&[(&sc.zvn, e), (&sc.next_c, s), (&sc.a_next, a)], n, &mut sc.critic_in);
        let cin = &sc.critic_in[..n * w];
        let [c0, c1] = &mut self.caches.q;
        let [q0, q1] = &mut sc.q;
        let (nets, tp) = (&self.nets, &self.target.data);
        maple_nn::parallel::join(
            || q0[..n].copy_from_slice(nets.q[0].forward(tp, cin, n, c0)),
            || q1[..n].copy_from_slice(nets.q[1].forward(tp, cin, n, c1)),
        );
        let clips = sac_core::bellman_targets(
            &sc.rew_c[..n],
            &sc.term_c[..n],
            &sc.q[0][..n],
            &sc.q[1][..n],
            &sc.logp_next[..n],
            alpha,
            self.cfg.gamma,
            self.cfg.q_target_bounds,
            &mut sc.y[..n],
        );
        let sum: f64 = sc.y[..n].iter().map(|&y| y as f64).sum();
        let k = sc.n_valid as f64;
        ((sum / k) as f32, (clips.low as f64 / k) as f32, (clips.high as f64 / k) as f32)
    }

    /// Step 3 without the optimiser: zeroes the value gradients, then accumulates
    /// `∂[½(L1 + L2)]/∂θ_value` through both critics (in parallel), VariBAD-MAPLE's value
    /// auxiliary loss, the value embedding and the value GRU. Returns `(L1, L2, mean Q1)` over
    /// the valid entries.
    pub(super) fn critic_backward(&mut self) -> (f32, f32, f32) {
        let losses = self.timed(Part::Critics, Self::critics_backward);
        if self.cfg.context {
            if self.vae.is_some() {
                self.timed(Part::Vae, Self::value_vae_backward);
            }
            self.timed(Part::ValueExtractorBackward, Self::value_extractor_backward);
        }
        losses
    }

    /// Both critics' forward, loss and backward (in parallel) into the zeroed value gradients,
    /// and with the context the critics' gradient at it (`dz`).
    fn critics_backward(&mut self) -> (f32, f32, f32) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let w = e + s + a;
        let inv = 1.0 / sc.n_valid as f32;
        concat_parts(&[(&sc.zv, e), (&sc.obs_c, s), (&sc.act_c, a)], n, &mut sc.critic_in);
        self.value.zero_grad();
        let ParamArena { data, grad, .. } = &mut self.value;
        let nets = &self.nets;
        let (cin, y) = (&sc.critic_in[..n * w], &sc.y[..n]);
        // One critic: forward, loss, backward into its own gradient slice. Returns
        // (Σ (Q − y)², Σ Q).
        let one = |j: usize,
                   g: &mut [f32],
                   cache: &mut MlpCache,
                   dq: &mut [f32],
                   dcin: &mut [f32]|
         -> (f64, f64) {
            let p = &data[nets.q_range[j].clone()];
            let q = nets.q_local[j].forward(p, cin, n, cache);
            let (mut loss, mut qsum) = (0.0f64, 0.0f64);
            for i in 0..n {
                let d = q[i] - y[i];
                loss += (d as f64) * (d as f64);
                // ∂½(L1 + L2)/∂Q_j = (Q_j − y) / N_valid.
                dq[i] = d * inv;
                qsum += q[i] as f64;
            }
            nets.q_local[j].backward(p, g, cin, &dq[..n], cache, Some(&mut dcin[..n * w]));
            (loss, qsum)
        };
        let (_, g_critics) = grad.split_at_mut(nets.q_range[0].start);
        let (g0, g1) = g_critics.split_at_mut(nets.q_range[0].len());
        let [c0, c1] = &mut self.caches.q;
        let [dq0, dq1] = &mut sc.dq;
        let [dc0, dc1] = &mut sc.dcin;
        let ((l1, q1_sum), (l2, _)) = maple_nn::parallel::join(
            || one(0, g0, c0, dq0, dc0),
            || one(1, &mut g1[..nets.q_range[1].len()], c1, dq1, dc1),
        );
        let nv = sc.n_valid as f64;
        let losses = ((l1 / nv) as f32, (l2 / nv) as f32, (q1_sum / nv) as f32);
        if self.cfg.context {
            for i in 0..n {
                for k in 0..e {
                    sc.dz[i * e + k] = sc.dcin[0][i * w + k] + sc.dcin[1][i * w + k];
                }
            }
        }
        losses
    }

    /// VariBAD-MAPLE: the value extractor's reconstruction + KL term joins the critic loss;
    /// the critics' gradient at the context they read goes on through it (unless
    /// `VaeOnly`), and the head's `∂/∂μ` is then the embedding's whole output gradient.
    fn value_vae_backward(&mut self) {
        let e = self.cfg.context_width();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        if let Some(v) = self.vae.as_mut() {
            let rl = v.value.shared().then_some(&sc.dz[..n * e]);
            v.last_value = v.value.loss_and_backward(&sc.vae_inputs(Extractor::Value), rl);
        }
    }

    /// The value embedding's and the value GRU's backward from the context gradient (the
    /// auxiliary head's `∂/∂μ` and `∂/∂h` with VariBAD-MAPLE).
    fn value_extractor_backward(&mut self) {
        let hd = self.cfg.rnn_hidden;
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let ParamArena { data, grad, .. } = &mut self.value;
        let (p, g) = (&data[..], &mut grad[..]);
        let e = self.cfg.embed_dim;
        let dz = match &self.vae {
            Some(v) => &v.value.d_mu[..n * e],
            None => &sc.dz[..n * e],
        };
        self.nets.v_emb.backward(
            p,
            g,
            &sc.yc_v[..n * hd],
            dz,
            &mut self.caches.v_emb,
            Some(&mut sc.dh_c[..n * hd]),
        );
        if let Some(v) = &self.vae {
            add_into(&mut sc.dh_c[..n * hd], &v.value.d_h);
        }
        scatter_rows(&sc.dh_c, &sc.vidx, hd, &mut sc.dh[..sc.mask.len() * hd]);
        let nt = self.caches.v_gru.batch() * self.caches.v_gru.steps();
        self.nets.v_gru.backward(
            p,
            g,
            &sc.x[..nt * self.cfg.extractor_in()],
            &sc.dh[..nt * hd],
            None,
            &mut self.caches.v_gru,
            None,
            None,
        );
    }
}
