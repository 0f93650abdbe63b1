//! Soft Actor-Critic (Haarnoja et al. 2018, "SAC: Algorithms and Applications"): twin critics
//! with Polyak-averaged targets, a tanh-squashed Gaussian actor, and automatic entropy tuning.
//!
//! [`Sac::update`] reads in the paper's order, on one [`Batch`]:
//! 1. target `y = r + γ(1 − d)(min_j Q̄_j(s′, a′) − α log π(a′|s′))`, `a′ ~ π(·|s′)`, clipped
//!    to [`SacConfig::q_target_bounds`] when set;
//! 2. critic regression `L_j = mean (Q_j(s, a) − y)²`, one Adam per critic;
//! 3. actor `L_π = mean (α log π(ã|s) − min_j Q_j(s, ã))`, `ã` reparameterised, with the
//!    critics just updated (CleanRL / Stable-Baselines3 order);
//! 4. temperature `L_α = −mean log α (log π(ã|s) + H̄)`, on `log α`;
//! 5. Polyak averaging `Q̄ ← τ Q + (1 − τ) Q̄`.
//!
//! Steps 3 and 4 swap with [`SacConfig::update_order`] = [`UpdateOrder::CriticAlphaActor`]
//! (the actor then uses the new α). The shared formulas live in [`crate::sac_core`].
//!
//! The offline baselines' options, each off by default (plain SAC, bit for bit):
//! [`SacConfig::backup_entropy`] = `false` drops `−α log π(a′|s′)` from step 1 (CQL, COMBO,
//! MOBILE); [`SacConfig::conservative`] adds CQL(H)'s importance-sampled conservative term
//! to each critic's loss in step 2 (CQL, COMBO: `sac/conservative.rs`, with
//! [`Sac::update_mixed`] telling real rows from model rows), and in its Lagrange form a
//! `log α′` step right after the critics'; [`SacConfig::actor_lr_decay_updates`] anneals the
//! actor's learning rate (cosine) before step 3; [`SacConfig::alpha_max`] clamps α after
//! step 4 (MOBILE). [`Sac::target_min_q`] gives MOBILE's penalty `min_k Q̄_k(s, ã)` at many
//! states. The step order stays critic → actor → α → Polyak; JCQL and KIT's CQL, COMBO and
//! MOBILE step the actor and α *before* the critics (on the critics of the previous update).
//!
//! Defaults ([`SacConfig::new`]) are the references' (docs/REFERENCES.md
//! R2.7, and the SAC paper's Table 1): γ 0.99, τ 0.005, Adam lr 3e-4 everywhere, batch 256,
//! [256, 256] ReLU networks, target entropy −|A|, α initialised to 1.
//!
//! ```
//! use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig};
//! use maple_core::Rng;
//! let mut cfg = SacConfig::new(3, 1);
//! cfg.hidden = vec![16, 16];
//! cfg.batch_size = 8;
//! let mut rng = Rng::new(0);
//! let mut sac = Sac::new(cfg, &mut rng).unwrap();
//! let mut buf = ReplayBuffer::new(100, 3, 1);
//! for i in 0..20 {
//!     let s = [i as f32 / 20.0; 3];
//!     buf.push(&s, &[0.1], 1.0, &s, false);
//! }
//! let mut batch = Batch::new(8, 3, 1);
//! buf.sample(8, &mut rng, &mut batch);
//! let m = sac.update(&batch, &mut rng);
//! assert!(m.qf1_loss.is_finite() && m.alpha < 1.0);
//! let (a, _logp) = sac.act(&[0.0; 3], 1, true, &mut rng);
//! assert!(a[0].abs() < 1.0);
//! ```
//!
//! The replay buffer and its batches are [`ReplayBuffer`], [`Batch`] and [`sample_mixed`]
//! (`sac/replay.rs`); saving and loading, [`Sac::save`], [`Sac::save_state`] (`sac/io.rs`);
//! the configuration, [`SacConfig`] (`sac/config.rs`).

mod config;
mod conservative;
mod io;
mod replay;
mod target_q;

pub use config::{ConservativeConfig, ConservativeStates, CqlLagrange, SacConfig};
pub use conservative::{alpha_prime_step, conservative_term};
pub use replay::{Batch, ReplayBuffer, sample_mixed};
pub use target_q::QScratch;

use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::{concat_rows, split_halves};
use maple_nn::{
    Activation, Adam, AdamConfig, GaussianCache, GaussianHeadConfig, Init, Mlp, MlpCache,
    ParamArena, TanhGaussian, parallel,
};

use crate::sac_core::{self, UpdateOrder};
use crate::twin::{Critic, regress_critic, twin_critics};
use conservative::{Conservative, ConservativeMetrics};

/// What can go wrong building, saving or loading a [`Sac`].
#[derive(Debug, thiserror::Error)]
pub enum SacError {
    /// A configuration field cannot work.
    #[error("invalid SAC config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why, and what a valid value is.
        reason: String,
    },
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] maple_nn::NnError),
    /// Reading or writing a training-state file ([`Sac::save_state`]) failed, or the file is
    /// damaged, of another kind, or does not fit.
    #[error("SAC training state: {0}")]
    State(#[from] TensorFileError),
}

/// The [`maple_core::tensor_file::KIND_KEY`] of [`Sac::save_state`] files.
pub const STATE_KIND: &str = "sac_state";
/// The [`maple_core::tensor_file::KIND_KEY`] of [`ReplayBuffer::save`] files.
pub const REPLAY_BUFFER_KIND: &str = "replay_buffer";

/// What one update measured (CleanRL's metric names in the comments).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SacMetrics {
    /// `losses/qf1_loss`: the TD part `mean (Q1(s, a) − y)²` (the conservative term, when on,
    /// is reported through [`SacMetrics::cql_diff`]).
    pub qf1_loss: f32,
    /// `losses/qf2_loss` (TD part, as `qf1_loss`).
    pub qf2_loss: f32,
    /// `losses/qf1_values`: mean Q1(s, a) on the batch.
    pub q1_mean: f32,
    /// `losses/actor_loss`.
    pub actor_loss: f32,
    /// `losses/alpha` after the update.
    pub alpha: f32,
    /// `losses/alpha_loss`.
    pub alpha_loss: f32,
    /// Mean `−log π(ã|s)` of the fresh actions (an entropy estimate).
    pub entropy: f32,
    /// The conservative term's `(diff_1 + diff_2)/2`, `diff_k = mean_down[T · logsumexp] −
    /// mean_up Q_k(s, a)` before the critic step (0 without [`SacConfig::conservative`]).
    pub cql_diff: f32,
    /// CQL's Lagrange multiplier `α′` after its step (0 without [`CqlLagrange`]).
    pub alpha_prime: f32,
}

/// Each critic's `(loss, mean Q)` of a critic step.
type TwinStats = ((f32, f32), (f32, f32));

/// The SAC agent: actor, twin critics and their targets, temperature, optimisers, scratch.
pub struct Sac {
    cfg: SacConfig,
    actor: ParamArena,
    actor_net: Mlp,
    actor_opt: Adam,
    actor_cache: MlpCache,
    critic_net: Mlp,
    critics: [Critic; 2],
    head: TanhGaussian,
    head_cache: GaussianCache,
    log_alpha: f32,
    alpha_opt: Adam,
    updates: u64,
    scratch: Scratch,
    /// The conservative term's `log α′` and candidate scratch (with [`SacConfig::conservative`]).
    conservative: Option<Box<Conservative>>,
}

struct Scratch {
    mean: Vec<f32>,
    log_std: Vec<f32>,
    eps: Vec<f32>,
    a_pi: Vec<f32>,
    logp: Vec<f32>,
    sa: Vec<f32>,
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
    dsa: [Vec<f32>; 2],
    q: [Vec<f32>; 2],
    dmean: Vec<f32>,
    dlog_std: Vec<f32>,
    dout: Vec<f32>,
    da: Vec<f32>,
    dlogp: Vec<f32>,
}

impl Scratch {
    fn new(b: usize, s: usize, a: usize) -> Self {
        Scratch {
            mean: vec![0.0; b * a],
            log_std: vec![0.0; b * a],
            eps: vec![0.0; b * a],
            a_pi: vec![0.0; b * a],
            logp: vec![0.0; b],
            sa: vec![0.0; b * (s + a)],
            y: vec![0.0; b],
            dq: [vec![0.0; b], vec![0.0; b]],
            dsa: [vec![0.0; b * (s + a)], vec![0.0; b * (s + a)]],
            q: [vec![0.0; b], vec![0.0; b]],
            dmean: vec![0.0; b * a],
            dlog_std: vec![0.0; b * a],
            dout: vec![0.0; b * 2 * a],
            da: vec![0.0; b * a],
            dlogp: vec![0.0; b],
        }
    }
}

impl std::fmt::Debug for Sac {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sac")
            .field("cfg", &self.cfg)
            .field("alpha", &self.alpha())
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl Sac {
    /// Validates `cfg` and builds the networks (PyTorch `nn.Linear` default initialisation),
    /// targets equal to the critics.
    pub fn new(cfg: SacConfig, rng: &mut Rng) -> Result<Self, SacError> {
        cfg.validate()?;
        let (s, a, b) = (cfg.obs_dim, cfg.act_dim, cfg.batch_size);
        let mut sizes = cfg.hidden.clone();
        sizes.push(2 * a);
        let mut actor = ParamArena::new();
        let actor_net =
            Mlp::new(&mut actor, "actor", s, &sizes, Activation::Relu, Activation::Identity);
        actor_net.init(&mut actor.data, Init::TorchLinear, rng);
        let (critic_net, critics) =
            twin_critics(&cfg.hidden, s + a, cfg.critic_lr, b, Init::TorchLinear, rng);
        let conservative =
            cfg.conservative.as_ref().map(|c| Box::new(Conservative::new(c, &critic_net, b, s, a)));
        let head = TanhGaussian(GaussianHeadConfig {
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
            mean_clip: None,
        });
        Ok(Sac {
            actor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), actor.len()),
            actor_cache: actor_net.cache(b),
            actor,
            actor_net,
            critic_net,
            critics,
            head,
            head_cache: GaussianCache::new(b, a),
            log_alpha: cfg.init_alpha.ln(),
            alpha_opt: Adam::new(AdamConfig::torch_adam(cfg.alpha_lr), 1),
            updates: 0,
            scratch: Scratch::new(b, s, a),
            conservative,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// Current temperature α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The actor's parameters (names `actor.fc{i}.weight` `[out, in]` / `.bias`).
    pub fn actor_params(&self) -> &ParamArena {
        &self.actor
    }

    /// Actions for `obs[n, S]`: a sample of the tanh-Gaussian (`deterministic = false`) or
    /// `tanh(μ)`. Also returns `log π(a|s)` per row (of the sample; for the deterministic action,
    /// its density under the policy). Allocates per call; meant for acting, not for updates.
    pub fn act(
        &self,
        obs: &[f32],
        n: usize,
        deterministic: bool,
        rng: &mut Rng,
    ) -> (Vec<f32>, Vec<f32>) {
        let a = self.cfg.act_dim;
        let mut cache = self.actor_net.cache(n);
        let out = self.actor_net.forward(&self.actor.data, obs, n, &mut cache);
        let (mut mean, mut log_std) = (vec![0.0; n * a], vec![0.0; n * a]);
        split_halves(out, a, n, &mut mean, &mut log_std);
        let mut action = vec![0.0; n * a];
        let mut logp = vec![0.0; n];
        if deterministic {
            self.head.deterministic(&mean, &mut action);
            self.head.log_prob(&mean, &log_std, &action, n, a, &mut logp);
        } else {
            let mut eps = vec![0.0; n * a];
            rng.fill_normal(&mut eps);
            let mut hc = GaussianCache::new(n, a);
            self.head.sample(&mean, &log_std, &eps, n, &mut action, &mut logp, &mut hc);
        }
        (action, logp)
    }

    /// The deterministic action of [`Sac::act`] as an ONNX graph: input `observation
    /// [batch, S]`, output `action [batch, A]` = `tanh(clip(μ))`.
    pub fn onnx_policy(&self) -> OnnxGraph {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut g = OnnxGraph::new();
        let obs = g.input("observation", s, "s_t");
        let mean = self.actor_net.onnx(&mut g, &self.actor.data, &obs, "actor", 0..a);
        let action = self.head.onnx_deterministic(&mut g, &mean);
        g.output(&action, "action", a, "tanh(clip(mean)): the deterministic action a_t");
        g
    }

    /// `(Q1(s, a), Q2(s, a))` for `obs[n, S]`, `act[n, A]` (online critics).
    pub fn q_values(&self, obs: &[f32], act: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut sa = vec![0.0; n * (s + a)];
        concat_rows(obs, s, act, a, n, &mut sa);
        let mut cache = self.critic_net.cache(n);
        let q1 = self.critic_net.forward(&self.critics[0].arena.data, &sa, n, &mut cache).to_vec();
        let q2 = self.critic_net.forward(&self.critics[1].arena.data, &sa, n, &mut cache).to_vec();
        (q1, q2)
    }

    /// Runs the actor on `obs[n, S]` (n ≤ batch size) and samples `a_pi` / `logp` into scratch.
    fn policy_sample(&mut self, obs: &[f32], n: usize, rng: &mut Rng) {
        let a = self.cfg.act_dim;
        let sc = &mut self.scratch;
        let out = self.actor_net.forward(&self.actor.data, obs, n, &mut self.actor_cache);
        split_halves(out, a, n, &mut sc.mean, &mut sc.log_std);
        rng.fill_normal(&mut sc.eps[..n * a]);
        self.head.sample(
            &sc.mean[..n * a],
            &sc.log_std[..n * a],
            &sc.eps[..n * a],
            n,
            &mut sc.a_pi[..n * a],
            &mut sc.logp[..n],
            &mut self.head_cache,
        );
    }

    /// One SAC update on `batch` (at most `batch_size` rows, all real data); see the module
    /// docs for the order. Equals [`Sac::update_mixed`]`(batch, batch.len, rng)`.
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) -> SacMetrics {
        self.update_mixed(batch, batch.len, rng)
    }

    /// One update on a batch whose first `n_real` rows are real data and the rest model rows
    /// (how [`sample_mixed`] fills a [`Batch`]); the split matters only to the conservative
    /// term ([`ConservativeStates`], the push-up over the real rows).
    pub fn update_mixed(&mut self, batch: &Batch, n_real: usize, rng: &mut Rng) -> SacMetrics {
        let b = batch.len;
        assert!(
            b > 0 && b <= self.cfg.batch_size && n_real <= b,
            "batch of {b} rows ({n_real} real), capacity {}",
            self.cfg.batch_size
        );
        // 1. Bellman target y = r + γ(1 − d)(min_j Q̄_j(s′, a′) − α log π(a′|s′)), stop-gradient.
        self.bellman_target(batch, rng);
        // 2. Critic regression on (s, a), the two critics in parallel, one Adam each (with the
        //    conservative term: its candidates first, then `log α′`'s step after the critics').
        let (((qf1_loss, q1_mean), (qf2_loss, _)), cql) = match self.conservative {
            None => (self.critic_step(batch), ConservativeMetrics::default()),
            Some(_) => self.conservative_critic_step(batch, n_real, rng),
        };
        // 3./4. Actor and temperature on one fresh sample ã ~ π(·|s), in the configured order.
        self.policy_sample(&batch.obs, b, rng);
        let inv_b = 1.0 / b as f32;
        let mean_logp = self.scratch.logp[..b].iter().sum::<f32>() * inv_b;
        let (actor_loss, alpha_loss) = match self.cfg.update_order {
            UpdateOrder::CriticActorAlpha => {
                let actor_loss = self.actor_step(&batch.obs, b);
                (actor_loss, self.temperature_step(mean_logp))
            }
            UpdateOrder::CriticAlphaActor => {
                let alpha_loss = self.temperature_step(mean_logp);
                (self.actor_step(&batch.obs, b), alpha_loss)
            }
        };
        // 5. Polyak averaging of the target critics.
        self.polyak_targets();
        self.updates += 1;
        SacMetrics {
            qf1_loss,
            qf2_loss,
            q1_mean,
            actor_loss,
            alpha: self.log_alpha.exp(),
            alpha_loss,
            entropy: -mean_logp,
            cql_diff: cql.cql_diff,
            alpha_prime: cql.alpha_prime,
        }
    }

    /// Step 1: `a′ ~ π(·|s′)` ([`Self::policy_sample`] on `batch.next_obs`), the target critics
    /// at `(s′, a′)` and the (clipped) Bellman target into `scratch.y`.
    fn bellman_target(&mut self, batch: &Batch, rng: &mut Rng) {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        // Without the entropy backup, α = 0 drops the `−α log π(a′|s′)` term.
        let alpha = if self.cfg.backup_entropy { self.log_alpha.exp() } else { 0.0 };
        self.policy_sample(&batch.next_obs, b, rng);
        let sc = &mut self.scratch;
        concat_rows(&batch.next_obs, s, &sc.a_pi, a, b, &mut sc.sa);
        let [c1, c2] = &mut self.critics;
        twin_q(&self.critic_net, [(&c1.target, &mut c1.cache), (&c2.target, &mut c2.cache)], sc, b);
        sac_core::bellman_targets(
            &batch.rew[..b],
            &batch.done[..b],
            &sc.q[0][..b],
            &sc.q[1][..b],
            &sc.logp[..b],
            alpha,
            self.cfg.gamma,
            self.cfg.q_target_bounds,
            &mut sc.y[..b],
        );
    }

    /// Step 2: each critic regressed on `scratch.y` at `(s, a)`, in parallel. Returns each
    /// critic's `(loss, mean Q)`.
    fn critic_step(&mut self, batch: &Batch) -> TwinStats {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let sc = &mut self.scratch;
        concat_rows(&batch.obs, s, &batch.act, a, b, &mut sc.sa);
        let (net, sa, y) = (&self.critic_net, &sc.sa[..b * (s + a)], &sc.y[..b]);
        let [c1, c2] = &mut self.critics;
        let [d1, d2] = &mut sc.dq;
        parallel::join(
            || regress_critic(c1, net, sa, y, &mut d1[..b]),
            || regress_critic(c2, net, sa, y, &mut d2[..b]),
        )
    }

    /// Step 5: Polyak averaging `Q̄ ← τ Q + (1 − τ) Q̄` of both target critics.
    fn polyak_targets(&mut self) {
        for c in &mut self.critics {
            sac_core::polyak_targets(&mut c.target.data, &c.arena.data, self.cfg.tau);
        }
    }

    /// The actor step on the sample [`Self::policy_sample`] left in scratch for `obs[b, S]`:
    /// minimise `mean(α log π(ã|s) − min_j Q_j(s, ã))`, `ã = tanh(μ + σε)`, with the current α
    /// and critics. Returns the actor loss.
    fn actor_step(&mut self, obs: &[f32], b: usize) -> f32 {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        if self.cfg.actor_lr_decay_updates.is_some() {
            self.actor_opt.cfg.lr = self.cfg.actor_lr_at(self.updates);
        }
        let alpha = self.log_alpha.exp();
        let net = &self.critic_net;
        let sc = &mut self.scratch;
        concat_rows(obs, s, &sc.a_pi, a, b, &mut sc.sa);
        let [c1, c2] = &mut self.critics;
        twin_q(net, [(&c1.arena, &mut c1.cache), (&c2.arena, &mut c2.cache)], sc, b);
        let [q1, q2] = &sc.q;
        let inv_b = 1.0 / b as f32;
        let mut actor_loss = 0.0f32;
        let [d1, d2] = &mut sc.dq;
        sac_core::actor_min_q_gradients(
            alpha,
            &sc.logp[..b],
            &q1[..b],
            &q2[..b],
            inv_b,
            &mut d1[..b],
            &mut d2[..b],
            &mut sc.dlogp[..b],
            |t| actor_loss += t * inv_b,
        );
        let [x1, x2] = &mut sc.dsa;
        parallel::join(
            || net.backward_input_only(&c1.arena.data, &d1[..b], &mut c1.cache, x1),
            || net.backward_input_only(&c2.arena.data, &d2[..b], &mut c2.cache, x2),
        );
        for r in 0..b {
            for j in 0..a {
                let k = r * (s + a) + s + j;
                sc.da[r * a + j] = x1[k] + x2[k];
            }
        }
        self.head.backward(
            Some(&sc.da[..b * a]),
            Some(&sc.dlogp[..b]),
            &self.head_cache,
            &mut sc.dmean[..b * a],
            &mut sc.dlog_std[..b * a],
        );
        concat_rows(&sc.dmean[..b * a], a, &sc.dlog_std[..b * a], a, b, &mut sc.dout);
        self.actor.zero_grad();
        let (p, g) = self.actor.split();
        self.actor_net.backward(p, g, obs, &sc.dout[..b * 2 * a], &mut self.actor_cache, None);
        let ParamArena { data, grad, .. } = &mut self.actor;
        self.actor_opt.step(data, grad);
        actor_loss
    }

    /// The temperature step (`f32` batch mean `mean_logp` of the fresh actions' log π), then
    /// the clamp `log α ≤ ln(alpha_max)` when [`SacConfig::alpha_max`] is set. Returns the α
    /// loss.
    fn temperature_step(&mut self, mean_logp: f32) -> f32 {
        let h_bar = self.cfg.target_entropy();
        let loss = sac_core::temperature_step(
            &mut self.log_alpha,
            &mut self.alpha_opt,
            mean_logp,
            h_bar,
            self.cfg.auto_alpha,
        );
        if let Some(max) = self.cfg.alpha_max {
            self.log_alpha = self.log_alpha.min(max.ln());
        }
        loss
    }
}

/// Both critics (parameters `params[j]`, caches) on the first `b` rows of `sc.sa`, in
/// parallel, into `sc.q`.
fn twin_q(net: &Mlp, params: [(&ParamArena, &mut MlpCache); 2], sc: &mut Scratch, b: usize) {
    let [(p1, c1), (p2, c2)] = params;
    let sa = &sc.sa[..b * net.in_dim()];
    let [q1, q2] = &mut sc.q;
    parallel::join(
        || q1[..b].copy_from_slice(net.forward(&p1.data, sa, b, c1)),
        || q2[..b].copy_from_slice(net.forward(&p2.data, sa, b, c2)),
    );
}

#[cfg(test)]
mod tests;
