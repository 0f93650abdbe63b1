//! Acting: one policy step for many rows, the value extractor's step, ONNX export of the
//! step, and the refresh encoder of stored hidden states.

use super::ContextSac;
use super::PolicyInput;
use super::extractors::{Columns, encode_rows};
use super::vae;
use maple_core::Rng;
use maple_data::{EXTRACTOR_INPUT_EXTRA, Extractor, SequenceEncoder};
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::{concat_parts, split_halves};
use maple_nn::{GaussianCache, GruCache, MlpCache};

/// Rows one acting task computes at a time, so that a block's buffers stay small (the GRU step
/// touches about 1.6 MB for 256 rows at MAPLE's sizes, by its buffer sizes; 128, 512 and 1,024
/// rows measured no faster). Blocks start at multiples of this count whatever the thread
/// count, so the results do not depend on it.
pub const ACT_BLOCK_ROWS: usize = 256;

/// Acting buffers for up to `capacity` rows ([`ContextSac::act_scratch`]): the draws and
/// log-probabilities of all rows, and one block's buffers per acting task.
pub struct ContextActScratch {
    capacity: usize,
    eps: Vec<f32>,
    /// `[capacity, embed_dim]` draws of the sampled contexts ([`PolicyInput::Sample`] with
    /// sampled actions; empty otherwise).
    eps_z: Vec<f32>,
    logp: Vec<f32>,
    /// `[capacity, embed_dim]`: the context `z = φ^π(h_t)` each row acted on (VariBAD-MAPLE:
    /// the posterior mean `μ` its input was built from).
    z: Vec<f32>,
    blocks: Vec<ActBlock>,
}

/// The inputs and outputs of some rows of one [`ContextSac::act_into`] call.
struct ActRows<'a> {
    obs: &'a [f32],
    last_action: &'a [f32],
    last_reward: &'a [f32],
    hidden: &'a [f32],
    /// The normal draws (`None`: deterministic actions).
    eps: Option<&'a [f32]>,
    /// The draws of the sampled contexts `z̃ = μ + σ ε` (`None`: the policy reads `μ` or
    /// `[μ, log σ²]`).
    eps_z: Option<&'a [f32]>,
    action: &'a mut [f32],
    new_hidden: &'a mut [f32],
    logp: &'a mut [f32],
    /// `[rows, embed_dim]` contexts out.
    z: &'a mut [f32],
}

impl<'a> ActRows<'a> {
    /// The first `k` rows and the rest.
    fn split_at(self, k: usize, s: usize, a: usize, hd: usize) -> (ActRows<'a>, ActRows<'a>) {
        let e = self.z.len() / self.logp.len().max(1);
        let (o0, o1) = self.obs.split_at(k * s);
        let (l0, l1) = self.last_action.split_at(k * a);
        let (r0, r1) = self.last_reward.split_at(k);
        let (h0, h1) = self.hidden.split_at(k * hd);
        let (e0, e1) = match self.eps {
            Some(e) => {
                let (x, y) = e.split_at(k * a);
                (Some(x), Some(y))
            }
            None => (None, None),
        };
        let (ez0, ez1) = match self.eps_z {
            Some(z) => {
                let (x, y) = z.split_at(k * e);
                (Some(x), Some(y))
            }
            None => (None, None),
        };
        let (a0, a1) = self.action.split_at_mut(k * a);
        let (n0, n1) = self.new_hidden.split_at_mut(k * hd);
        let (p0, p1) = self.logp.split_at_mut(k);
        let (z0, z1) = self.z.split_at_mut(k * e);
        (
            ActRows {
                obs: o0,
                last_action: l0,
                last_reward: r0,
                hidden: h0,
                eps: e0,
                eps_z: ez0,
                action: a0,
                new_hidden: n0,
                logp: p0,
                z: z0,
            },
            ActRows {
                obs: o1,
                last_action: l1,
                last_reward: r1,
                hidden: h1,
                eps: e1,
                eps_z: ez1,
                action: a1,
                new_hidden: n1,
                logp: p1,
                z: z1,
            },
        )
    }
}

/// One task's buffers for [`ACT_BLOCK_ROWS`] rows.
struct ActBlock {
    x: Vec<f32>,
    actor_in: Vec<f32>,
    /// The policy side's `log σ` head and the context built from it (the auxiliary task with
    /// a context read from the posterior; else unused).
    ls: Option<MlpCache>,
    ctx: Vec<f32>,
    mean: Vec<f32>,
    log_std: Vec<f32>,
    gru: GruCache,
    emb: MlpCache,
    actor: MlpCache,
    head: GaussianCache,
}

impl ContextActScratch {
    /// `log π(a|·)` per row, `[capacity]`: the first `n` entries are the last
    /// [`ContextSac::act_into`]'s rows.
    pub fn log_probs(&self) -> &[f32] {
        &self.logp
    }

    /// The contexts `z = φ^π(h_t)` (the policy extractor's embedding of the new hidden state)
    /// the last [`ContextSac::act_into`]'s rows acted on, `[capacity, embed_dim]`: the first
    /// `n` rows are that call's (the read-out of Appendix F.5). With the auxiliary task this
    /// is the posterior mean `μ` under every [`PolicyInput`] (the actor read `μ`, a sample
    /// `μ + σ ε`, or `[μ, log σ²]` built from it).
    pub fn contexts(&self) -> &[f32] {
        &self.z
    }
}

impl std::fmt::Debug for ContextActScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContextActScratch")
            .field("capacity", &self.capacity)
            .finish_non_exhaustive()
    }
}

impl ContextSac {
    /// Buffers for acting on up to `capacity` rows at once: one block of
    /// [`ACT_BLOCK_ROWS`] rows per thread of the pool (as many as `capacity` needs).
    pub fn act_scratch(&self, capacity: usize) -> ContextActScratch {
        let a = self.cfg.act_dim;
        let rows = capacity.clamp(1, ACT_BLOCK_ROWS);
        let tasks =
            maple_nn::parallel::threads().clamp(1, capacity.div_ceil(ACT_BLOCK_ROWS).max(1));
        let sampled = self.cfg.vae.as_ref().is_some_and(|v| v.policy_input == PolicyInput::Sample);
        ContextActScratch {
            capacity,
            eps: vec![0.0; capacity * a],
            eps_z: vec![0.0; if sampled { capacity * self.cfg.embed_dim } else { 0 }],
            logp: vec![0.0; capacity],
            z: vec![0.0; capacity * self.cfg.embed_dim],
            blocks: (0..tasks).map(|_| self.act_block(rows)).collect(),
        }
    }

    fn act_block(&self, rows: usize) -> ActBlock {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.embed_dim);
        let ew = e * self.cfg.context_factor();
        let ls = self.cfg.reads_posterior().then(|| {
            self.vae.as_ref().expect("the auxiliary task is built").policy.log_std_cache(rows)
        });
        ActBlock {
            x: vec![0.0; rows * self.cfg.extractor_in()],
            actor_in: vec![0.0; rows * (ew + s)],
            ctx: vec![0.0; if ls.is_some() { rows * ew } else { 0 }],
            ls,
            mean: vec![0.0; rows * a],
            log_std: vec![0.0; rows * a],
            gru: self.nets.p_gru.cache(rows, 1),
            emb: self.nets.p_emb.cache(rows),
            actor: self.nets.actor.cache(rows),
            head: GaussianCache::new(rows, a),
        }
    }

    /// The policy extractor's context `z = φ^π(h)` of `n` hidden states `[n, rnn_hidden]`
    /// (`[n, embed_dim]`): the embedding the actor reads (VariBAD-MAPLE: the posterior mean
    /// `μ`, from which the actor's input is built; [`PolicyInput`]).
    pub fn policy_context(&self, hidden: &[f32], n: usize) -> Vec<f32> {
        let mut cache = self.nets.p_emb.cache(n);
        let z = self.nets.p_emb.forward(
            &self.policy.data,
            &hidden[..n * self.cfg.rnn_hidden],
            n,
            &mut cache,
        );
        z[..n * self.cfg.embed_dim].to_vec()
    }

    /// Zero hidden states for `n` rows (an episode or trajectory start), `[n, rnn_hidden]`.
    pub fn initial_hidden(&self, n: usize) -> Vec<f32> {
        vec![0.0; n * self.cfg.rnn_hidden]
    }

    /// One policy step for `n` rows without allocating: the GRU consumes `(s_t, a_{t−1})` (and
    /// `r_{t−1}`, `last_reward[n]`, with [`reward_input`]; unread otherwise)
    /// from `hidden = h_{t−1}` (`[n, rnn_hidden]`, as stored in the pools), writing `h_t` into
    /// `new_hidden`; the action is `tanh(μ)` (`deterministic`, evaluation) or a sample (model
    /// rollouts; `n·A` normal draws from `rng`), written into `action[n, A]`; returns
    /// `log π(a|·)` per row in `sc` ([`ContextActScratch::log_probs`]). With the auxiliary
    /// task's [`PolicyInput::Sample`] a sampled action also reads a sampled context
    /// `z̃ = μ + σ ε` (`n·E` more draws, after the action's), a deterministic one the mean `μ`;
    /// [`PolicyInput::MeanLogvar`] reads `[μ, log σ²]` either way.
    ///
    /// [`reward_input`]: super::ContextSacConfig::reward_input
    #[allow(clippy::too_many_arguments)]
    pub fn act_into(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        deterministic: bool,
        rng: &mut Rng,
        sc: &mut ContextActScratch,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        assert!(n <= sc.capacity, "act_into: {n} rows, scratch holds {}", sc.capacity);
        let eps = if deterministic {
            None
        } else {
            rng.fill_normal(&mut sc.eps[..n * a]);
            Some(&sc.eps[..n * a])
        };
        let ez = n * self.cfg.embed_dim;
        let eps_z = if deterministic || sc.eps_z.is_empty() {
            None
        } else {
            rng.fill_normal(&mut sc.eps_z[..ez]);
            Some(&sc.eps_z[..ez])
        };
        let rows = ActRows {
            obs: &obs[..n * s],
            last_action: &last_action[..n * a],
            last_reward: &last_reward[..n],
            hidden: &hidden[..n * hd],
            eps,
            eps_z,
            action: &mut action[..n * a],
            new_hidden: &mut new_hidden[..n * hd],
            logp: &mut sc.logp[..n],
            z: &mut sc.z[..n * self.cfg.embed_dim],
        };
        self.act_rows(rows, &mut sc.blocks);
    }

    /// The extractors' input rows `x[n, extractor_in]`: `concat(s_t, a_{t−1})`, then `r_{t−1}`
    /// with [`reward_input`](super::ContextSacConfig::reward_input).
    fn extractor_input(&self, obs: &[f32], last: &[f32], last_r: &[f32], n: usize, x: &mut [f32]) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        if self.cfg.reward_input {
            concat_parts(&[(obs, s), (last, a), (last_r, 1)], n, x);
        } else {
            concat_parts(&[(obs, s), (last, a)], n, x);
        }
    }

    /// One step of the value extractor's GRU for `n` rows, without allocating: consumes
    /// `(s_t, a_{t−1})` (and `r_{t−1}` with [`reward_input`]) from
    /// `hidden = h^Q_{t−1}` (`[n, rnn_hidden]`) and writes `h^Q_t` into
    /// `new_hidden`. A model rollout stored in several windows needs it for the value
    /// extractor's state at each window's first step; nothing else of the critics runs.
    ///
    /// [`reward_input`]: super::ContextSacConfig::reward_input
    pub fn value_step_into(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        sc: &mut ContextActScratch,
        new_hidden: &mut [f32],
    ) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        let blk = &mut sc.blocks[0];
        let mut r0 = 0;
        while r0 < n {
            let k = ACT_BLOCK_ROWS.min(n - r0);
            let r1 = r0 + k;
            self.extractor_input(
                &obs[r0 * s..r1 * s],
                &last_action[r0 * a..r1 * a],
                &last_reward[r0..r1],
                k,
                &mut blk.x,
            );
            self.nets.v_gru.step(
                &self.value.data,
                &blk.x[..k * self.cfg.extractor_in()],
                &hidden[r0 * hd..r1 * hd],
                k,
                &mut new_hidden[r0 * hd..r1 * hd],
                &mut blk.gru,
            );
            r0 = r1;
        }
    }

    /// Acts on `r` with one task per block buffer: the rows are split between the tasks at
    /// block boundaries, and each task goes through its rows one block at a time.
    fn act_rows(&self, r: ActRows<'_>, blocks: &mut [ActBlock]) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        let n = r.logp.len();
        let nb = n.div_ceil(ACT_BLOCK_ROWS);
        let left_blocks = nb * (blocks.len() / 2) / blocks.len().max(1);
        if blocks.len() > 1 && left_blocks > 0 {
            let k = left_blocks * ACT_BLOCK_ROWS;
            let (bl, br) = blocks.split_at_mut(blocks.len() / 2);
            let (left, right) = r.split_at(k, s, a, hd);
            maple_nn::parallel::join(|| self.act_rows(left, bl), || self.act_rows(right, br));
            return;
        }
        let blk = &mut blocks[0];
        let mut r = r;
        while !r.logp.is_empty() {
            let k = ACT_BLOCK_ROWS.min(r.logp.len());
            let (head, rest) = r.split_at(k, s, a, hd);
            self.act_one_block(head, blk);
            r = rest;
        }
    }

    /// One block (at most [`ACT_BLOCK_ROWS`] rows): GRU step, embedding, actor, head.
    fn act_one_block(&self, r: ActRows<'_>, blk: &mut ActBlock) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.embed_dim);
        let ew = self.cfg.context_width();
        let n = r.logp.len();
        let p = &self.policy.data;
        self.extractor_input(r.obs, r.last_action, r.last_reward, n, &mut blk.x);
        let inw = self.cfg.extractor_in();
        self.nets.p_gru.step(p, &blk.x[..n * inw], r.hidden, n, r.new_hidden, &mut blk.gru);
        let z = self.nets.p_emb.forward(p, r.new_hidden, n, &mut blk.emb);
        r.z.copy_from_slice(&z[..n * e]);
        // The context the actor reads: μ, or (the auxiliary task) z̃ = μ + σ ε with sampled
        // actions under `Sample`, or [μ, log σ²] under `MeanLogvar`.
        let input = self.cfg.vae.as_ref().map(|v| v.policy_input);
        let posterior = match input {
            Some(PolicyInput::MeanLogvar) => true,
            Some(PolicyInput::Sample) => r.eps_z.is_some(),
            _ => false,
        };
        let ctx: &[f32] = match (posterior, self.vae.as_ref(), blk.ls.as_mut(), input) {
            (true, Some(v), Some(cache), Some(input)) => {
                let ls = v.policy.log_std_forward(r.new_hidden, n, cache);
                let eps = r.eps_z.unwrap_or(&[]);
                for i in 0..n {
                    let eps = eps.get(i * e..(i + 1) * e).unwrap_or(&[]);
                    let (mu, ls) = (&z[i * e..(i + 1) * e], &ls[i * e..(i + 1) * e]);
                    vae::read_one(input, mu, ls, eps, &mut blk.ctx, i);
                }
                &blk.ctx[..n * ew]
            }
            _ => z,
        };
        concat_parts(&[(ctx, ew), (r.obs, s)], n, &mut blk.actor_in);
        let out = self.nets.actor.forward(p, &blk.actor_in[..n * (ew + s)], n, &mut blk.actor);
        split_halves(out, a, n, &mut blk.mean, &mut blk.log_std);
        let (mean, log_std) = (&blk.mean[..n * a], &blk.log_std[..n * a]);
        match r.eps {
            None => {
                self.head.deterministic(mean, r.action);
                self.head.log_prob(mean, log_std, r.action, n, a, r.logp);
            }
            Some(eps) => {
                self.head.sample(mean, log_std, eps, n, r.action, r.logp, &mut blk.head);
            }
        }
    }

    /// The deterministic policy step of [`ContextSac::act_into`] as an ONNX graph: inputs
    /// `observation [batch, S]`, `prev_action [batch, A]` (zero at an episode's start) and
    /// `hidden [batch, rnn_hidden]` (zero at the start); outputs `action [batch, A]` =
    /// `tanh(clip(μ))`, `next_hidden [batch, rnn_hidden]` (feed it back as `hidden`) and
    /// `context [batch, embed_dim]`, the embedding `z` the actor read (VariBAD-MAPLE: the
    /// posterior mean `μ`, which is what a deterministic step reads under
    /// [`PolicyInput::Sample`] and [`PolicyInput::Mean`]; under [`PolicyInput::MeanLogvar`] the
    /// actor reads `[μ, log σ²]`, the graph computing the `log σ` head too).
    pub fn onnx_policy_step(&self) -> OnnxGraph {
        let (s, a, hd, e) =
            (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden, self.cfg.embed_dim);
        let p = &self.policy.data;
        let mut g = OnnxGraph::new();
        let obs = g.input("observation", s, "s_t");
        let prev = g.input("prev_action", a, "a_{t-1}; zeros at the start of an episode");
        let h = g.input("hidden", hd, "policy GRU state h_{t-1}; zeros at the start of an episode");
        let x = if self.cfg.reward_input {
            let r = g.input("prev_reward", 1, "r_{t-1}; zero at the start of an episode");
            g.concat(&[&obs, &prev, &r])
        } else {
            g.concat(&[&obs, &prev])
        };
        let h1 = self.nets.p_gru.onnx_step(&mut g, p, &x, &h, "policy_gru");
        let z = self.nets.p_emb.onnx(&mut g, p, &h1, "policy_embed", 0..e);
        let actor_in = match (&self.vae, self.cfg.vae.as_ref().map(|v| v.policy_input)) {
            // VariBAD's input: [μ, log σ²] = [z, 2·log σ(h_t)].
            (Some(v), Some(PolicyInput::MeanLogvar)) => {
                let ls = v.policy.onnx_log_std(&mut g, &h1, "vae_policy_log_std");
                let two = g.constant("two", &[], vec![2.0]);
                let logvar = g.op("Mul", &[&ls, &two]);
                g.concat(&[&z, &logvar, &obs])
            }
            _ if self.cfg.context_width() > 0 => g.concat(&[&z, &obs]),
            _ => obs,
        };
        let mean = self.nets.actor.onnx(&mut g, p, &actor_in, "actor", 0..a);
        let action = self.head.onnx_deterministic(&mut g, &mean);
        g.output(&action, "action", a, "tanh(clip(mean)): the deterministic action a_t");
        g.output(&h1, "next_hidden", hd, "h_t: feed back as `hidden` at the next step");
        g.output(&z, "context", e, "the policy context z_t the actor read");
        g
    }

    /// [`ContextSac::act_into`] with fresh buffers: returns `(action[n, A], new_hidden[n, Hd])`.
    pub fn act(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        deterministic: bool,
        rng: &mut Rng,
    ) -> (Vec<f32>, Vec<f32>) {
        let mut sc = self.act_scratch(n);
        let mut action = vec![0.0; n * self.cfg.act_dim];
        let mut h = vec![0.0; n * self.cfg.rnn_hidden];
        self.act_into(
            obs,
            last_action,
            last_reward,
            hidden,
            n,
            deterministic,
            rng,
            &mut sc,
            &mut action,
            &mut h,
        );
        (action, h)
    }

    /// A [`SequenceEncoder`] running `which` extractor's GRU from zero over padded whole
    /// trajectories, for [`maple_data::EnvPool::refresh_hidden`]. It steps one column at a
    /// time, so its memory is `O(B·Hd)` whatever the trajectory length; blocks of rows run in
    /// parallel (rows are independent; each block steps through all columns on its own).
    pub fn encoder(&self, which: Extractor) -> impl SequenceEncoder + '_ {
        let (gru, p) = match which {
            Extractor::Policy => (self.nets.p_gru, &self.policy.data),
            Extractor::Value => (self.nets.v_gru, &self.value.data),
        };
        // The pool's rows are `(s, a_{t−1}, r_{t−1})`; without the reward input the GRU reads
        // the first `S + A` columns.
        let stride = self.cfg.obs_dim + self.cfg.act_dim + EXTRACTOR_INPUT_EXTRA;
        let (inw, hd) = (self.cfg.extractor_in(), self.cfg.rnn_hidden);
        move |x: &[f32], _lengths: &[usize], b: usize, t: usize, out: &mut [f32]| {
            let cols = Columns { stride, width: inw };
            encode_rows(gru, p, &x[..b * t * stride], &mut out[..b * t * hd], t, cols, hd);
        }
    }
}
