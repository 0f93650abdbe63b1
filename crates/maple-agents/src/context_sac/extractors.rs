//! Step 1 of the update: both context extractors over the window, the extra step, and the
//! embeddings of the valid entries.

use super::ContextSac;
use super::Part;
use super::vae::ReadInputs;
use maple_data::SequenceBatch;
use maple_nn::rows::{concat_parts, gather_rows};
use maple_nn::{Gru, GruCache, Mlp, MlpCache};

/// One extractor's part of [`ContextSac::forward_extractors`]: its buffers and caches.
struct Side<'a> {
    gru: Gru,
    emb: &'a Mlp,
    p: &'a [f32],
    h0: &'a [f32],
    gc: &'a mut GruCache,
    step: &'a mut GruCache,
    ec: &'a mut MlpCache,
    enc: &'a mut MlpCache,
    y: &'a mut [f32],
    h_extra: &'a mut [f32],
    yc: &'a mut [f32],
    hnc: &'a mut [f32],
    z: &'a mut [f32],
    zn: &'a mut [f32],
}

/// What both sides read: the GRU inputs, mask, lengths and the valid entries.
struct Shared<'a> {
    x: &'a [f32],
    x_extra: &'a [f32],
    mask: &'a [f32],
    lens: &'a [usize],
    vidx: &'a [usize],
    rows: usize,
    steps: usize,
    hd: usize,
    e: usize,
}

/// The GRU over the window from the stored state, the extra step from the final state, the
/// valid entries' outputs `yc` and next-step states `hnc` (the output of column k + 1 inside
/// the valid prefix, the extra step at the last valid column), and their embeddings.
fn run_side(io: Side<'_>, sh: &Shared<'_>) {
    let (b, t, hd, e) = (sh.rows, sh.steps, sh.hd, sh.e);
    let (n, inw, nv) = (b * t, sh.x.len() / (b * t), sh.vidx.len());
    io.gru.forward(
        io.p,
        sh.x,
        Some(&io.h0[..b * hd]),
        Some(sh.mask),
        b,
        t,
        &mut io.y[..n * hd],
        io.gc,
    );
    io.gru.step(
        io.p,
        &sh.x_extra[..b * inw],
        io.gc.final_hidden(),
        b,
        &mut io.h_extra[..b * hd],
        io.step,
    );
    for (i, &o) in sh.vidx.iter().enumerate() {
        let (r, k) = (o / t, o % t);
        io.yc[i * hd..(i + 1) * hd].copy_from_slice(&io.y[o * hd..(o + 1) * hd]);
        let src = if k + 1 < sh.lens[r] {
            &io.y[(o + 1) * hd..(o + 2) * hd]
        } else {
            &io.h_extra[r * hd..(r + 1) * hd]
        };
        io.hnc[i * hd..(i + 1) * hd].copy_from_slice(src);
    }
    io.z[..nv * e].copy_from_slice(io.emb.forward(io.p, &io.yc[..nv * hd], nv, io.ec));
    io.zn[..nv * e].copy_from_slice(io.emb.forward(io.p, &io.hnc[..nv * hd], nv, io.enc));
}

/// Rows per block below which [`encode_rows`] stops splitting.
const ENCODE_MIN_ROWS: usize = 64;

/// Which leading columns of input rows `stride` wide the GRU reads (`width ≤ stride`).
#[derive(Clone, Copy)]
pub(super) struct Columns {
    pub(super) stride: usize,
    pub(super) width: usize,
}

/// The refresh encoder's work on the rows of `x[B, T, stride]` → `out[B, T, hd]`, the GRU
/// reading each step's first `width` columns: halves of at least [`ENCODE_MIN_ROWS`] rows in
/// parallel, each stepping through the `T` columns.
pub(super) fn encode_rows(
    gru: Gru,
    p: &[f32],
    x: &[f32],
    out: &mut [f32],
    t: usize,
    cols: Columns,
    hd: usize,
) {
    let Columns { stride, width: inw } = cols;
    let b = x.len() / (t * stride).max(1);
    if b >= 2 * ENCODE_MIN_ROWS {
        let half = b / 2;
        let (xa, xb) = x.split_at(half * t * stride);
        let (oa, ob) = out.split_at_mut(half * t * hd);
        maple_nn::parallel::join(
            || encode_rows(gru, p, xa, oa, t, cols, hd),
            || encode_rows(gru, p, xb, ob, t, cols, hd),
        );
        return;
    }
    let mut cache = gru.cache(b, 1);
    let mut xt = vec![0.0f32; b * inw];
    let mut h = vec![0.0f32; b * hd];
    let mut hn = vec![0.0f32; b * hd];
    for k in 0..t {
        for r in 0..b {
            let o = (r * t + k) * stride;
            xt[r * inw..(r + 1) * inw].copy_from_slice(&x[o..o + inw]);
        }
        gru.step(p, &xt, &h, b, &mut hn, &mut cache);
        for r in 0..b {
            let o = (r * t + k) * hd;
            out[o..o + hd].copy_from_slice(&hn[r * hd..(r + 1) * hd]);
        }
        std::mem::swap(&mut h, &mut hn);
    }
}

impl ContextSac {
    /// Step 1: both extractors over the window ([`Self::run_extractors`]), VariBAD-MAPLE's
    /// contexts from the posteriors, and the actor on the current inputs (the policy's
    /// parameters do not change before step 5, and the target reuses most of its rows).
    pub(super) fn forward_extractors(&mut self, batch: &SequenceBatch) {
        self.timed(Part::GruForward, |ag| ag.run_extractors(batch));
        if self.sc.post && self.vae.is_some() {
            self.timed(Part::Vae, |ag| ag.read_posterior_contexts(batch.dims.horizon));
        }
        self.timed(Part::ActorForward, Self::actor_forward_current);
    }

    /// Both GRUs over the window from the stored start states, the extra step, the
    /// embeddings now and next of the valid entries (the two extractors in parallel). Fills
    /// `x`, `mask`, `lens`, `vidx`, `win`, `yc_*`, `zp`, `zv`, `zpn`, `zvn` and the
    /// valid entries' batch data and noise (`*_c`).
    fn run_extractors(&mut self, batch: &SequenceBatch) {
        self.extractor_inputs(batch);
        self.mark_valid_entries(batch);
        self.gather_valid_entries(batch);
        if self.cfg.context {
            self.run_sides(batch);
        }
    }

    /// The GRU input rows `x[N, extractor_in]`: `concat(s_t, a_{t−1})`, then `r_{t−1}` with
    /// [`reward_input`](super::ContextSacConfig::reward_input).
    fn extractor_inputs(&mut self, batch: &SequenceBatch) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let n = batch.rows * batch.dims.horizon;
        if self.cfg.reward_input {
            let parts =
                [(&batch.observations[..], s), (&batch.last_actions, a), (&batch.last_rewards, 1)];
            concat_parts(&parts, n, &mut self.sc.x);
        } else {
            concat_parts(&[(&batch.observations, s), (&batch.last_actions, a)], n, &mut self.sc.x);
        }
    }

    /// Each row's valid prefix (`lens`, `n_valid`, `vidx`), the input of its extra step
    /// `(s_{t+1}, a_t(, r_t))` at its last valid column (`win.x_extra`), and the 0/1 `mask`.
    fn mark_valid_entries(&mut self, batch: &SequenceBatch) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let (b, t) = (batch.rows, batch.dims.horizon);
        let n = b * t;
        let inw = self.cfg.extractor_in();
        let sc = &mut self.sc;
        sc.n_valid = 0;
        sc.vidx.clear();
        for r in 0..b {
            let l = batch.valid[r * t..(r + 1) * t].iter().filter(|&&v| v > 0.0).count();
            sc.lens[r] = l;
            sc.n_valid += l;
            sc.vidx.extend(r * t..r * t + l);
            let c = l.max(1) - 1;
            let o = r * t + c;
            sc.win.x_extra[r * inw..r * inw + s]
                .copy_from_slice(&batch.next_observations[o * s..(o + 1) * s]);
            sc.win.x_extra[r * inw + s..r * inw + s + a]
                .copy_from_slice(&batch.actions[o * a..(o + 1) * a]);
            if self.cfg.reward_input {
                // The extra step reads this column's reward as its previous reward.
                sc.win.x_extra[r * inw + s + a] = batch.rewards[o];
            }
        }
        for (m, &v) in sc.mask[..n].iter_mut().zip(&batch.valid[..n]) {
            *m = if v > 0.0 { 1.0 } else { 0.0 };
        }
    }

    /// The valid entries' batch data and noise, gathered into the dense `*_c` buffers.
    fn gather_valid_entries(&mut self, batch: &SequenceBatch) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let sc = &mut self.sc;
        let vidx = &sc.vidx;
        gather_rows(&batch.observations, vidx, s, &mut sc.obs_c);
        gather_rows(&batch.actions, vidx, a, &mut sc.act_c);
        gather_rows(&batch.next_observations, vidx, s, &mut sc.next_c);
        gather_rows(&batch.rewards, vidx, 1, &mut sc.rew_c);
        gather_rows(&batch.terminals, vidx, 1, &mut sc.term_c);
        gather_rows(&sc.eps_next, vidx, a, &mut sc.eps_next_c);
        gather_rows(&sc.eps_pi, vidx, a, &mut sc.eps_pi_c);
    }

    /// Both extractors ([`run_side`]) in parallel on the inputs and valid entries marked
    /// before: the outputs, next-step states and embeddings of the valid entries.
    fn run_sides(&mut self, batch: &SequenceBatch) {
        let (hd, e) = (self.cfg.rnn_hidden, self.cfg.embed_dim);
        let (b, t) = (batch.rows, batch.dims.horizon);
        let (n, inw) = (b * t, self.cfg.extractor_in());
        let (sc, ca) = (&mut self.sc, &mut self.caches);
        // With a context built from the posterior, the embeddings go to `mu_*` first.
        let (zp, zpn, zv, zvn) = if sc.post {
            (&mut sc.mu_p, &mut sc.win.mun_p, &mut sc.mu_v, &mut sc.win.mun_v)
        } else {
            (&mut sc.zp, &mut sc.zpn, &mut sc.zv, &mut sc.zvn)
        };
        let shared = Shared {
            x: &sc.x[..n * inw],
            x_extra: &sc.win.x_extra,
            mask: &sc.mask[..n],
            lens: &sc.lens,
            vidx: &sc.vidx,
            rows: b,
            steps: t,
            hd,
            e,
        };
        let policy = Side {
            gru: self.nets.p_gru,
            emb: &self.nets.p_emb,
            p: &self.policy.data,
            h0: &batch.policy_hidden,
            gc: &mut ca.p_gru,
            step: &mut ca.step,
            ec: &mut ca.p_emb,
            enc: &mut ca.emb_next,
            y: &mut sc.win.y_p,
            h_extra: &mut sc.win.h_extra,
            yc: &mut sc.yc_p,
            hnc: &mut sc.win.hnc_p,
            z: zp,
            zn: zpn,
        };
        let value = Side {
            gru: self.nets.v_gru,
            emb: &self.nets.v_emb,
            p: &self.value.data,
            h0: &batch.value_hidden,
            gc: &mut ca.v_gru,
            step: &mut ca.step_v,
            ec: &mut ca.v_emb,
            enc: &mut ca.emb_next_v,
            y: &mut sc.win.y_v,
            h_extra: &mut sc.win.h_extra_v,
            yc: &mut sc.yc_v,
            hnc: &mut sc.win.hnc_v,
            z: zv,
            zn: zvn,
        };
        let sh = &shared;
        maple_nn::parallel::join(|| run_side(policy, sh), || run_side(value, sh));
    }

    /// VariBAD-MAPLE: the contexts the actor and the critics read, from each side's posterior
    /// (`steps` columns per row).
    fn read_posterior_contexts(&mut self, steps: usize) {
        let sc = &mut self.sc;
        let Some(v) = self.vae.as_mut() else { return };
        v.policy.read_contexts(
            &ReadInputs {
                h: &sc.yc_p,
                hn: &sc.win.hnc_p,
                mu: &sc.mu_p,
                mun: &sc.win.mun_p,
                vidx: &sc.vidx,
                steps,
                lens: &sc.lens,
            },
            &mut sc.zp,
            &mut sc.zpn,
        );
        v.value.read_contexts(
            &ReadInputs {
                h: &sc.yc_v,
                hn: &sc.win.hnc_v,
                mu: &sc.mu_v,
                mun: &sc.win.mun_v,
                vidx: &sc.vidx,
                steps,
                lens: &sc.lens,
            },
            &mut sc.zv,
            &mut sc.zvn,
        );
    }
}
