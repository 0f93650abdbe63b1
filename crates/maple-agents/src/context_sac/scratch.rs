//! The buffers and caches an update works in, allocated once at construction.

use super::ContextSacConfig;
use super::vae::VaeInputs;
use maple_data::Extractor;
use maple_nn::{GaussianCache, Gru, GruCache, Mlp, MlpCache};

/// Preallocated buffers of one update, `N = batch_rows · horizon` entries.
pub(super) struct Scratch {
    /// `[N, S+A]` GRU inputs `concat(s_t, a_{t−1})`.
    pub(super) x: Vec<f32>,
    /// `[B, S+A]` inputs of the extra step `(s_{t+1}, a_t)` at each row's last valid column.
    pub(super) x_extra: Vec<f32>,
    /// `[B]` valid columns per row.
    pub(super) lens: Vec<usize>,
    /// `[N, Hd]` GRU outputs, policy and value.
    pub(super) y_p: Vec<f32>,
    pub(super) y_v: Vec<f32>,
    /// `[B, Hd]` extra-step state, policy and value.
    pub(super) h_extra: Vec<f32>,
    pub(super) h_extra_v: Vec<f32>,
    /// `[V]` the valid entries `r·T + k` in row-major order (`V = n_valid`): everything after
    /// the GRUs runs on these entries only (padding contributes exactly zero).
    pub(super) vidx: Vec<usize>,
    /// `[V, Hd]` GRU outputs and next-step states of the valid entries.
    pub(super) yc_p: Vec<f32>,
    pub(super) yc_v: Vec<f32>,
    pub(super) hnc_p: Vec<f32>,
    pub(super) hnc_v: Vec<f32>,
    /// `[V, ·]` the batch's valid entries: `s`, `a`, `s′`, `r`, `d`, and the two noises.
    pub(super) obs_c: Vec<f32>,
    pub(super) act_c: Vec<f32>,
    pub(super) next_c: Vec<f32>,
    pub(super) rew_c: Vec<f32>,
    pub(super) term_c: Vec<f32>,
    pub(super) eps_next_c: Vec<f32>,
    pub(super) eps_pi_c: Vec<f32>,
    /// `[V, Hd]` embedding-input gradient of the valid entries (scattered into `dh`).
    pub(super) dh_c: Vec<f32>,
    /// `[V, A]` actor outputs at the next-state inputs.
    pub(super) mean_n: Vec<f32>,
    pub(super) log_std_n: Vec<f32>,
    /// Valid entries whose next-state actor input is not the next entry's current one, and
    /// their inputs `[·, E + S]`.
    pub(super) extra: Vec<usize>,
    pub(super) actor_in_x: Vec<f32>,
    /// `[V, E·f]` the contexts the actor and the critics read, now / next: the embeddings
    /// (MAPLE; [`PolicyInput::Mean`]), or built from the posterior ([`Scratch::post`]).
    pub(super) zp: Vec<f32>,
    pub(super) zv: Vec<f32>,
    pub(super) zpn: Vec<f32>,
    pub(super) zvn: Vec<f32>,
    /// Whether the contexts are built from the posterior ([`VaeConfig::reads_posterior`]);
    /// then the embeddings `μ` now / next, `[V, E]`, are these (else empty).
    pub(super) post: bool,
    pub(super) mu_p: Vec<f32>,
    pub(super) mu_v: Vec<f32>,
    pub(super) mun_p: Vec<f32>,
    pub(super) mun_v: Vec<f32>,
    pub(super) actor_in: Vec<f32>,
    pub(super) critic_in: Vec<f32>,
    pub(super) mean: Vec<f32>,
    pub(super) log_std: Vec<f32>,
    pub(super) eps_next: Vec<f32>,
    pub(super) eps_pi: Vec<f32>,
    pub(super) a_next: Vec<f32>,
    pub(super) logp_next: Vec<f32>,
    pub(super) a_pi: Vec<f32>,
    pub(super) logp: Vec<f32>,
    pub(super) y: Vec<f32>,
    pub(super) q: [Vec<f32>; 2],
    pub(super) dq: [Vec<f32>; 2],
    pub(super) dcin: [Vec<f32>; 2],
    pub(super) dz: Vec<f32>,
    pub(super) dh: Vec<f32>,
    pub(super) dmean: Vec<f32>,
    pub(super) dlog_std: Vec<f32>,
    pub(super) dout: Vec<f32>,
    pub(super) dain: Vec<f32>,
    pub(super) da: Vec<f32>,
    pub(super) dlogp: Vec<f32>,
    pub(super) mask: Vec<f32>,
    pub(super) n_valid: usize,
}

impl Scratch {
    /// What `which` extractor's auxiliary task reads: its GRU outputs and embeddings of the
    /// valid entries, and their data (needs [`ContextSac::forward_extractors`]).
    pub(super) fn vae_inputs(&self, which: Extractor) -> VaeInputs<'_> {
        let (h, mu) = match (which, self.post) {
            (Extractor::Policy, false) => (&self.yc_p, &self.zp),
            (Extractor::Value, false) => (&self.yc_v, &self.zv),
            (Extractor::Policy, true) => (&self.yc_p, &self.mu_p),
            (Extractor::Value, true) => (&self.yc_v, &self.mu_v),
        };
        VaeInputs {
            h,
            mu,
            obs: &self.obs_c,
            act: &self.act_c,
            next: &self.next_c,
            rew: &self.rew_c,
            vidx: &self.vidx,
        }
    }

    pub(super) fn new(c: &ContextSacConfig) -> Self {
        let (b, s, a, hd, e) = (c.batch_rows, c.obs_dim, c.act_dim, c.rnn_hidden, c.embed_dim);
        let n = b * c.horizon;
        let z = |k: usize| vec![0.0f32; k];
        // The width of the contexts the actor and the critics read (with the contexts on).
        let ew = e * c.context_factor();
        let post = c.reads_posterior();
        let np = if post { n * e } else { 0 };
        Scratch {
            x: z(n * c.extractor_in()),
            x_extra: z(b * c.extractor_in()),
            lens: vec![0; b],
            y_p: z(n * hd),
            y_v: z(n * hd),
            h_extra: z(b * hd),
            h_extra_v: z(b * hd),
            vidx: Vec::with_capacity(n),
            yc_p: z(n * hd),
            yc_v: z(n * hd),
            hnc_p: z(n * hd),
            hnc_v: z(n * hd),
            obs_c: z(n * s),
            act_c: z(n * a),
            next_c: z(n * s),
            rew_c: z(n),
            term_c: z(n),
            eps_next_c: z(n * a),
            eps_pi_c: z(n * a),
            dh_c: z(n * hd),
            mean_n: z(n * a),
            log_std_n: z(n * a),
            extra: Vec::with_capacity(n),
            actor_in_x: z(n * (ew + s)),
            zp: z(n * ew),
            zv: z(n * ew),
            zpn: z(n * ew),
            zvn: z(n * ew),
            post,
            mu_p: z(np),
            mu_v: z(np),
            mun_p: z(np),
            mun_v: z(np),
            actor_in: z(n * (ew + s)),
            critic_in: z(n * (ew + s + a)),
            mean: z(n * a),
            log_std: z(n * a),
            eps_next: z(n * a),
            eps_pi: z(n * a),
            a_next: z(n * a),
            logp_next: z(n),
            a_pi: z(n * a),
            logp: z(n),
            y: z(n),
            q: [z(n), z(n)],
            dq: [z(n), z(n)],
            dcin: [z(n * (ew + s + a)), z(n * (ew + s + a))],
            dz: z(n * ew),
            dh: z(n * hd),
            dmean: z(n * a),
            dlog_std: z(n * a),
            dout: z(n * 2 * a),
            dain: z(n * (ew + s)),
            da: z(n * a),
            dlogp: z(n),
            mask: z(n),
            n_valid: 0,
        }
    }
}

/// Layer definitions (where the parameters live) of both sides.
#[derive(Clone, Debug)]
pub(super) struct Nets {
    pub(super) p_gru: Gru,
    pub(super) p_emb: Mlp,
    pub(super) actor: Mlp,
    pub(super) v_gru: Gru,
    pub(super) v_emb: Mlp,
    pub(super) q: [Mlp; 2],
    /// The critics with slots relative to their own parameter range `q_range[j]` (so the two
    /// can be trained in parallel on disjoint slices of the value arena).
    pub(super) q_local: [Mlp; 2],
    pub(super) q_range: [std::ops::Range<usize>; 2],
    /// First parameter of the actor MLP in the policy arena (the extractor lies before it).
    pub(super) actor_start: usize,
    /// First parameter of the critics in the value arena (both critics lie after it).
    pub(super) critic_start: usize,
}

pub(super) struct Caches {
    pub(super) p_gru: GruCache,
    pub(super) v_gru: GruCache,
    pub(super) step: GruCache,
    pub(super) step_v: GruCache,
    pub(super) p_emb: MlpCache,
    pub(super) v_emb: MlpCache,
    pub(super) emb_next: MlpCache,
    pub(super) emb_next_v: MlpCache,
    pub(super) actor: MlpCache,
    pub(super) actor_next: MlpCache,
    pub(super) q: [MlpCache; 2],
    pub(super) head: GaussianCache,
}
