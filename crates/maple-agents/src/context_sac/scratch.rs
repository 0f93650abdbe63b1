//! The networks' layer layout, and the buffers and caches an update works in, allocated once at
//! construction.

use super::ContextSacConfig;
use super::vae::VaeInputs;
use maple_core::Rng;
use maple_data::Extractor;
use maple_nn::{Activation, GaussianCache, Gru, GruCache, Init, Mlp, MlpCache, ParamArena};

/// Preallocated buffers of one update, `N = batch_rows · horizon` entries.
pub(super) struct Scratch {
    /// `[N, S+A]` GRU inputs `concat(s_t, a_{t−1})`.
    pub(super) x: Vec<f32>,
    /// `[B]` valid columns per row.
    pub(super) lens: Vec<usize>,
    /// Step 1's own buffers (the GRUs over the window, the extra step, next-step states).
    pub(super) win: Window,
    /// `[V]` the valid entries `r·T + k` in row-major order (`V = n_valid`): everything after
    /// the GRUs runs on these entries only (padding contributes exactly zero).
    pub(super) vidx: Vec<usize>,
    /// `[V, Hd]` GRU outputs of the valid entries.
    pub(super) yc_p: Vec<f32>,
    pub(super) yc_v: Vec<f32>,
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
    /// then the embeddings `μ` now, `[V, E]`, are these (else empty; next: [`Window::mun_p`],
    /// [`Window::mun_v`]).
    pub(super) post: bool,
    pub(super) mu_p: Vec<f32>,
    pub(super) mu_v: Vec<f32>,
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
            lens: vec![0; b],
            win: Window::new(c),
            vidx: Vec::with_capacity(n),
            yc_p: z(n * hd),
            yc_v: z(n * hd),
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

/// The buffers only step 1 reads: the GRUs' outputs over the whole window, the extra step,
/// and the valid entries' next-step states (and embeddings, before their posterior context).
pub(super) struct Window {
    /// `[B, S+A]` inputs of the extra step `(s_{t+1}, a_t)` at each row's last valid column.
    pub(super) x_extra: Vec<f32>,
    /// `[N, Hd]` GRU outputs, policy and value.
    pub(super) y_p: Vec<f32>,
    pub(super) y_v: Vec<f32>,
    /// `[B, Hd]` extra-step state, policy and value.
    pub(super) h_extra: Vec<f32>,
    pub(super) h_extra_v: Vec<f32>,
    /// `[V, Hd]` next-step states of the valid entries, policy and value.
    pub(super) hnc_p: Vec<f32>,
    pub(super) hnc_v: Vec<f32>,
    /// With contexts built from the posterior ([`Scratch::post`]), the next-step embeddings
    /// `μ(h_{t+1})`, `[V, E]`, policy and value (else empty).
    pub(super) mun_p: Vec<f32>,
    pub(super) mun_v: Vec<f32>,
}

impl Window {
    /// Zeroed buffers for `c`'s batches (`N = batch_rows · horizon` entries).
    fn new(c: &ContextSacConfig) -> Self {
        let (b, hd) = (c.batch_rows, c.rnn_hidden);
        let n = b * c.horizon;
        let z = |k: usize| vec![0.0f32; k];
        let np = if c.reads_posterior() { n * c.embed_dim } else { 0 };
        Window {
            x_extra: z(b * c.extractor_in()),
            y_p: z(n * hd),
            y_v: z(n * hd),
            h_extra: z(b * hd),
            h_extra_v: z(b * hd),
            hnc_p: z(n * hd),
            hnc_v: z(n * hd),
            mun_p: z(np),
            mun_v: z(np),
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

impl Nets {
    /// The layer definitions of both sides for `cfg`, with their parameter arenas (policy:
    /// GRU, embedding, actor; value: GRU, embedding, Q1, Q2), not yet initialised.
    pub(super) fn new(cfg: &ContextSacConfig) -> (Nets, ParamArena, ParamArena) {
        let (s, a, hd, e) = (cfg.obs_dim, cfg.act_dim, cfg.rnn_hidden, cfg.embed_dim);
        let mut policy = ParamArena::new();
        let p_gru = Gru::new(&mut policy, "policy_gru", cfg.extractor_in(), hd);
        let p_emb =
            Mlp::new(&mut policy, "policy_embed", hd, &[e], Activation::Tanh, Activation::Tanh);
        let actor_start = policy.len();
        let mut sizes = cfg.actor_hidden.clone();
        sizes.push(2 * a);
        // The width of the context the actor and critics read (0 with the context off).
        let ew = cfg.context_width();
        let actor =
            Mlp::new(&mut policy, "actor", ew + s, &sizes, Activation::Relu, Activation::Identity);
        let mut value = ParamArena::new();
        let v_gru = Gru::new(&mut value, "value_gru", cfg.extractor_in(), hd);
        let v_emb =
            Mlp::new(&mut value, "value_embed", hd, &[e], Activation::Tanh, Activation::Tanh);
        let critic_start = value.len();
        let mut csizes = cfg.critic_hidden.clone();
        csizes.push(1);
        let mk = |arena: &mut ParamArena, name: &str| {
            Mlp::new(arena, name, ew + s + a, &csizes, Activation::Relu, Activation::Identity)
        };
        let q1_start = value.len();
        let q1 = mk(&mut value, "q1");
        let q2_start = value.len();
        let q2 = mk(&mut value, "q2");
        let q = [q1, q2];
        let q_range = [q1_start..q2_start, q2_start..value.len()];
        let nets = Nets {
            q_local: [localise(&q[0], q_range[0].start), localise(&q[1], q_range[1].start)],
            q_range,
            p_gru,
            p_emb,
            actor,
            v_gru,
            v_emb,
            q,
            actor_start,
            critic_start,
        };
        (nets, policy, value)
    }

    /// Initialises (PyTorch's defaults) in the order policy GRU, policy embedding, actor,
    /// value GRU, value embedding, Q1, Q2 — each from the caller's generator.
    pub(super) fn init(&self, policy: &mut ParamArena, value: &mut ParamArena, rng: &mut Rng) {
        self.p_gru.init_torch_default(&mut policy.data, rng);
        self.p_emb.init(&mut policy.data, Init::TorchLinear, rng);
        self.actor.init(&mut policy.data, Init::TorchLinear, rng);
        self.v_gru.init_torch_default(&mut value.data, rng);
        self.v_emb.init(&mut value.data, Init::TorchLinear, rng);
        for qj in &self.q {
            qj.init(&mut value.data, Init::TorchLinear, rng);
        }
    }
}

/// `m` with every slot shifted down by `start` (its parameters seen as a slice from `start`).
fn localise(m: &Mlp, start: usize) -> Mlp {
    let mut m = m.clone();
    for l in &mut m.layers {
        l.weight.offset -= start;
        l.bias.offset -= start;
    }
    m
}

/// The networks' forward caches of one update (`N = batch_rows · horizon` entries).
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

impl Caches {
    /// Caches of `nets` for `cfg`'s batches: the GRUs over `[B, T]` and one step, the
    /// embeddings, actor, critics and head on `N` entries.
    pub(super) fn new(nets: &Nets, cfg: &ContextSacConfig) -> Self {
        let (b, t) = (cfg.batch_rows, cfg.horizon);
        let n = b * t;
        Caches {
            p_gru: nets.p_gru.cache(b, t),
            v_gru: nets.v_gru.cache(b, t),
            step: nets.p_gru.cache(b, 1),
            step_v: nets.v_gru.cache(b, 1),
            p_emb: nets.p_emb.cache(n),
            v_emb: nets.v_emb.cache(n),
            emb_next: nets.p_emb.cache(n),
            emb_next_v: nets.v_emb.cache(n),
            actor: nets.actor.cache(n),
            actor_next: nets.actor.cache(n),
            q: [nets.q[0].cache(n), nets.q[1].cache(n)],
            head: GaussianCache::new(n, cfg.act_dim),
        }
    }
}
