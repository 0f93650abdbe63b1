//! TD3+BC (Fujimoto & Gu 2021, "A Minimalist Approach to Offline Reinforcement Learning"): TD3
//! with a behaviour-cloning term in the actor loss and normalised states
//! (/work/shared/spec/baselines.md §2; reference `sfujim/TD3_BC`, `TD3_BC.py::train`).
//!
//! [`Td3Bc::update`] reads in the reference's order, on one [`Batch`] of raw observations:
//! 0. `s̄ = (s − μ)/σ`, `s̄′ = (s′ − μ)/σ` with the dataset's [`ObsNormalizer`];
//! 1. target policy smoothing `ã′ = clip(π̄(s̄′) + clip(σ_ε ε, −c, c), −1, 1)`, `ε ~ N(0, I)`,
//!    and `y = r + γ(1 − d) min_k Q̄_k(s̄′, ã′)`;
//! 2. critics `L_Q = Σ_k mean_B (Q_k(s̄, a) − y)²`;
//! 3. on every `policy_freq`-th update (the reference's `total_it % policy_freq == 0`, `total_it`
//!    counted from 1, so updates 2, 4, 6, … at the default 2): the actor
//!    `L_π = −λ·mean_B Q_1(s̄, π(s̄)) + mean_{B,A}(π(s̄) − a)²`, `λ = α / mean_B|Q_1(s̄, π(s̄))|`
//!    detached, with the critics just updated; then Polyak `τ` on both target critics and on the
//!    target actor (targets move on actor updates only).
//!
//! Optimisers: one Adam per critic. The reference has one Adam over both critics' parameters;
//! Adam is element-wise and both critics step on every update, and the gradient of the summed
//! loss with respect to critic `k` is that of its own MSE, so the two are the same computation.
//!
//! ```
//! use maple_agents::sac::Batch;
//! use maple_agents::td3bc::{ObsNormalizer, Td3Bc, Td3BcConfig};
//! use maple_core::Rng;
//! let mut cfg = Td3BcConfig::new(3, 1);
//! cfg.hidden = vec![16, 16];
//! cfg.batch_size = 8;
//! let mut rng = Rng::new(0);
//! let mut agent = Td3Bc::new(cfg, ObsNormalizer::identity(3), &mut rng).unwrap();
//! let mut batch = Batch::new(8, 3, 1);
//! batch.rew.iter_mut().for_each(|r| *r = 1.0);
//! let first = agent.update(&batch, &mut rng);
//! let second = agent.update(&batch, &mut rng);
//! assert!(!first.actor_updated && second.actor_updated && second.lambda > 0.0);
//! ```
//!
//! Saving and loading: [`Td3Bc::save`], [`Td3Bc::save_state`] (`td3bc/io.rs`); the pure
//! formulas: [`smoothed_target_actions`], [`actor_objective`] (`td3bc/objective.rs`).

mod io;
mod objective;

pub use crate::normalize::ObsNormalizer;
pub use objective::{ActorObjective, actor_objective, bellman_targets, smoothed_target_actions};

use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::concat_rows;
use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, MlpCache, ParamArena, parallel};

use crate::sac::Batch;
use crate::sac_core;
use crate::twin::{Critic, regress_critic, twin_critics};

/// What can go wrong building, saving or loading a [`Td3Bc`].
#[derive(Debug, thiserror::Error)]
pub enum Td3BcError {
    /// A configuration field (or the normaliser) cannot work.
    #[error("invalid TD3+BC config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why, and what a valid value is.
        reason: String,
    },
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] maple_nn::NnError),
    /// Reading or writing a training-state file ([`Td3Bc::save_state`]) failed, or the file is
    /// damaged, of another kind, or does not fit.
    #[error("TD3+BC training state: {0}")]
    State(#[from] TensorFileError),
}

/// The [`maple_core::tensor_file::KIND_KEY`] of [`Td3Bc::save_state`] files.
pub const STATE_KIND: &str = "td3bc_state";

/// TD3+BC's hyper-parameters (baselines.md §2), checked by [`Td3BcConfig::validate`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Td3BcConfig {
    /// Observation dimension `S`.
    pub obs_dim: usize,
    /// Action dimension `A` (actions in `[−1, 1]^A`, `max_action` = 1, baselines.md §1).
    pub act_dim: usize,
    /// Hidden widths of the actor and of each critic (ReLU). Reference `[256, 256]`
    /// (baselines.md §2: TD3BC `Actor`, `Critic`).
    pub hidden: Vec<usize>,
    /// Discount γ. Reference 0.99 (§2: TD3BC `main.py` argparse).
    pub gamma: f32,
    /// Polyak rate τ of the target critics and the target actor. Reference 0.005 (§2: TD3BC
    /// `main.py` argparse).
    pub tau: f32,
    /// Actor Adam learning rate. Reference 3e-4 (§2: TD3BC `TD3_BC.__init__`).
    pub actor_lr: f32,
    /// Critic Adam learning rate. Reference 3e-4 (§2: TD3BC `TD3_BC.__init__`).
    pub critic_lr: f32,
    /// Minibatch size of one update. Reference 256 (§2: TD3BC `main.py` argparse).
    pub batch_size: usize,
    /// Standard deviation σ of the target policy smoothing noise. Reference 0.2 (§2: TD3BC
    /// `main.py` argparse, × max_action = 1).
    pub policy_noise: f32,
    /// Clip c of the target policy smoothing noise. Reference 0.5 (§2: TD3BC `main.py` argparse,
    /// × max_action = 1).
    pub noise_clip: f32,
    /// The actor and the targets update on every `policy_freq`-th update. Reference 2 (§2:
    /// TD3BC `main.py` argparse).
    pub policy_freq: u32,
    /// BC weight α of `λ = α / mean|Q|`. Reference 2.5 on all tasks (§2: TD3BC argparse; CORL
    /// `td3_bc` yamls).
    pub alpha: f32,
}

impl Td3BcConfig {
    /// The reference defaults for `obs_dim`-dimensional observations and `act_dim` actions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Td3BcConfig {
            obs_dim,
            act_dim,
            hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 256,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            alpha: 2.5,
        }
    }

    /// Checks every field; the message says what to change.
    pub fn validate(&self) -> Result<(), Td3BcError> {
        let bad = |field: &'static str, reason: String| Err(Td3BcError::Config { field, reason });
        if self.obs_dim == 0 || self.act_dim == 0 {
            return bad("obs_dim/act_dim", "dimensions must be positive".into());
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", format!("{:?}: need at least one positive width", self.hidden));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", format!("{} is outside [0, 1]", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", format!("{} is outside (0, 1]", self.tau));
        }
        for (f, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("{v} must be positive and finite"));
            }
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        let non_negative = [
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
            ("alpha", self.alpha),
        ];
        for (f, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(f, format!("{v} must be non-negative and finite"));
            }
        }
        if self.policy_freq == 0 {
            return bad("policy_freq", "must be at least 1 (1 = actor on every update)".into());
        }
        Ok(())
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Td3BcMetrics {
    /// `L_Q = Σ_k mean (Q_k(s̄, a) − y)²` (the reference's `critic_loss`).
    pub critic_loss: f32,
    /// Mean `Q_1(s̄, a)` on the batch, before the critic step.
    pub q1_mean: f32,
    /// `L_π` (0 on a critic-only update).
    pub actor_loss: f32,
    /// The behaviour-cloning term `mean_{B,A}(π(s̄) − a)²` (0 on a critic-only update).
    pub bc_loss: f32,
    /// `λ = α / mean|Q_1(s̄, π(s̄))|` (0 on a critic-only update).
    pub lambda: f32,
    /// Whether this update trained the actor and moved the targets.
    pub actor_updated: bool,
}

/// The TD3+BC agent: deterministic tanh actor and its target, twin critics and their targets,
/// the observation normaliser, optimisers and scratch.
pub struct Td3Bc {
    cfg: Td3BcConfig,
    normalizer: ObsNormalizer,
    actor: ParamArena,
    actor_target: ParamArena,
    actor_net: Mlp,
    actor_opt: Adam,
    actor_cache: MlpCache,
    critic_net: Mlp,
    critics: [Critic; 2],
    updates: u64,
    scratch: Scratch,
}

/// Per-update buffers, sized for `batch_size` rows.
struct Scratch {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    eps: Vec<f32>,
    a_next: Vec<f32>,
    sa: Vec<f32>,
    y: Vec<f32>,
    q: [Vec<f32>; 2],
    dq: [Vec<f32>; 2],
    dsa: Vec<f32>,
    pi: Vec<f32>,
    dpi: Vec<f32>,
}

impl Scratch {
    fn new(b: usize, s: usize, a: usize) -> Self {
        Scratch {
            obs: vec![0.0; b * s],
            next_obs: vec![0.0; b * s],
            eps: vec![0.0; b * a],
            a_next: vec![0.0; b * a],
            sa: vec![0.0; b * (s + a)],
            y: vec![0.0; b],
            q: [vec![0.0; b], vec![0.0; b]],
            dq: [vec![0.0; b], vec![0.0; b]],
            dsa: vec![0.0; b * (s + a)],
            pi: vec![0.0; b * a],
            dpi: vec![0.0; b * a],
        }
    }
}

impl std::fmt::Debug for Td3Bc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Td3Bc")
            .field("cfg", &self.cfg)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl Td3Bc {
    /// Validates `cfg` and `normalizer` and builds the networks (PyTorch `nn.Linear` default
    /// initialisation): the actor `S → hidden → A` with ReLU and a `tanh` output, twin critics
    /// on `[s̄, a]`, and targets equal to them.
    pub fn new(
        cfg: Td3BcConfig,
        normalizer: ObsNormalizer,
        rng: &mut Rng,
    ) -> Result<Self, Td3BcError> {
        cfg.validate()?;
        normalizer
            .check(cfg.obs_dim)
            .map_err(|reason| Td3BcError::Config { field: "normalizer", reason })?;
        let (s, a, b) = (cfg.obs_dim, cfg.act_dim, cfg.batch_size);
        let mut sizes = cfg.hidden.clone();
        sizes.push(a);
        let mut actor = ParamArena::new();
        let actor_net =
            Mlp::new(&mut actor, "actor", s, &sizes, Activation::Relu, Activation::Tanh);
        actor_net.init(&mut actor.data, Init::TorchLinear, rng);
        let (critic_net, critics) =
            twin_critics(&cfg.hidden, s + a, cfg.critic_lr, b, Init::TorchLinear, rng);
        Ok(Td3Bc {
            actor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), actor.len()),
            actor_cache: actor_net.cache(b),
            actor_target: actor.clone(),
            actor,
            actor_net,
            critic_net,
            critics,
            normalizer,
            updates: 0,
            scratch: Scratch::new(b, s, a),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Td3BcConfig {
        &self.cfg
    }

    /// The observation normaliser the agent applies to every observation it reads.
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.normalizer
    }

    /// Updates done so far (the reference's `total_it`).
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The actor's parameters (names `actor.fc{i}.weight` `[out, in]` / `.bias`).
    pub fn actor_params(&self) -> &ParamArena {
        &self.actor
    }

    /// The deterministic actions `tanh(actor((s − μ)/σ))` `[n, A]` for raw `obs[n, S]` (what
    /// [`crate::MemorylessPolicy::act`] returns either way). Allocates per call; meant for
    /// acting, not for updates.
    pub fn deterministic_action(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let mut x = vec![0.0; n * self.cfg.obs_dim];
        self.normalizer.apply(&obs[..n * self.cfg.obs_dim], &mut x);
        let mut cache = self.actor_net.cache(n);
        self.actor_net.forward(&self.actor.data, &x, n, &mut cache).to_vec()
    }

    /// [`Td3Bc::deterministic_action`] as an ONNX graph: input `observation [batch, S]` (raw),
    /// then `(observation − μ)/σ` as `Sub` and `Div` nodes against stored `μ`, `σ`, the actor
    /// MLP and its `Tanh`; output `action [batch, A]`.
    pub fn onnx_policy(&self) -> OnnxGraph {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut g = OnnxGraph::new();
        let obs = g.input("observation", s, "s_t, raw (unnormalised)");
        let mu = g.constant("obs_mean", &[s], self.normalizer.mean.clone());
        let sigma = g.constant("obs_std", &[s], self.normalizer.std.clone());
        let centred = g.op("Sub", &[&obs, &mu]);
        let x = g.op("Div", &[&centred, &sigma]);
        let action = self.actor_net.onnx(&mut g, &self.actor.data, &x, "actor", 0..a);
        g.output(
            &action,
            "action",
            a,
            "tanh(actor((s_t - mean)/std)): the deterministic action a_t",
        );
        g
    }

    /// `(Q1(s̄, a), Q2(s̄, a))` of the online critics for raw `obs_raw[n, S]` and `act[n, A]`.
    pub fn q_values(&self, obs_raw: &[f32], act: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut x = vec![0.0; n * s];
        self.normalizer.apply(&obs_raw[..n * s], &mut x);
        let mut sa = vec![0.0; n * (s + a)];
        concat_rows(&x, s, act, a, n, &mut sa);
        let mut cache = self.critic_net.cache(n);
        let q1 = self.critic_net.forward(&self.critics[0].arena.data, &sa, n, &mut cache).to_vec();
        let q2 = self.critic_net.forward(&self.critics[1].arena.data, &sa, n, &mut cache).to_vec();
        (q1, q2)
    }

    /// One TD3+BC update on `batch` (raw observations, at most `batch_size` rows); see the
    /// module docs for the order.
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Td3BcMetrics {
        let b = batch.len;
        assert!(
            b > 0 && b <= self.cfg.batch_size,
            "batch of {b} rows, capacity {}",
            self.cfg.batch_size
        );
        // 0. s̄ = (s − μ)/σ and s̄′ = (s′ − μ)/σ into scratch.
        self.normalise_batch(batch);
        // 1. y = r + γ(1 − d) min_k Q̄_k(s̄′, ã′), ã′ the smoothed target action.
        self.bellman_target(batch, rng);
        // 2. Both critics regressed on y at (s̄, a).
        let (critic_loss, q1_mean) = self.critic_step(batch);
        self.updates += 1;
        let mut m = Td3BcMetrics { critic_loss, q1_mean, ..Td3BcMetrics::default() };
        // 3. Every policy_freq-th update (total_it from 1): the actor, then all targets.
        if self.updates.is_multiple_of(u64::from(self.cfg.policy_freq)) {
            let obj = self.actor_step(&batch.act, b);
            self.polyak_targets();
            (m.actor_loss, m.bc_loss, m.lambda, m.actor_updated) =
                (obj.loss, obj.bc, obj.lambda, true);
        }
        m
    }

    /// Step 0: the batch's observations and next observations, normalised, into scratch.
    fn normalise_batch(&mut self, batch: &Batch) {
        let n = batch.len * self.cfg.obs_dim;
        let sc = &mut self.scratch;
        self.normalizer.apply(&batch.obs[..n], &mut sc.obs[..n]);
        self.normalizer.apply(&batch.next_obs[..n], &mut sc.next_obs[..n]);
    }

    /// Step 1: the target actor at `s̄′`, target policy smoothing, the target critics at
    /// `(s̄′, ã′)` and the Bellman target into `scratch.y`.
    fn bellman_target(&mut self, batch: &Batch, rng: &mut Rng) {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let sc = &mut self.scratch;
        let next_obs = &sc.next_obs[..b * s];
        let pi_next =
            self.actor_net.forward(&self.actor_target.data, next_obs, b, &mut self.actor_cache);
        rng.fill_normal(&mut sc.eps[..b * a]);
        let (sigma, clip) = (self.cfg.policy_noise, self.cfg.noise_clip);
        smoothed_target_actions(pi_next, &sc.eps[..b * a], sigma, clip, &mut sc.a_next[..b * a]);
        concat_rows(&sc.next_obs, s, &sc.a_next, a, b, &mut sc.sa);
        let sa = &sc.sa[..b * (s + a)];
        let net = &self.critic_net;
        let [c1, c2] = &mut self.critics;
        let [q1, q2] = &mut sc.q;
        parallel::join(
            || q1[..b].copy_from_slice(net.forward(&c1.target.data, sa, b, &mut c1.cache)),
            || q2[..b].copy_from_slice(net.forward(&c2.target.data, sa, b, &mut c2.cache)),
        );
        bellman_targets(
            &batch.rew[..b],
            &batch.done[..b],
            &q1[..b],
            &q2[..b],
            self.cfg.gamma,
            &mut sc.y[..b],
        );
    }

    /// Step 2: each critic regressed on `scratch.y` at `(s̄, a)`, in parallel, one Adam each.
    /// Returns `(L_Q, mean Q_1(s̄, a))`.
    fn critic_step(&mut self, batch: &Batch) -> (f32, f32) {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let sc = &mut self.scratch;
        concat_rows(&sc.obs, s, &batch.act, a, b, &mut sc.sa);
        let (net, sa, y) = (&self.critic_net, &sc.sa[..b * (s + a)], &sc.y[..b]);
        let [c1, c2] = &mut self.critics;
        let [d1, d2] = &mut sc.dq;
        let ((l1, q1_mean), (l2, _)) = parallel::join(
            || regress_critic(c1, net, sa, y, &mut d1[..b]),
            || regress_critic(c2, net, sa, y, &mut d2[..b]),
        );
        (l1 + l2, q1_mean)
    }

    /// Step 3: [`Self::actor_gradient`] and one Adam step on the actor.
    fn actor_step(&mut self, act: &[f32], b: usize) -> ActorObjective {
        let obj = self.actor_gradient(act, b);
        let ParamArena { data, grad, .. } = &mut self.actor;
        self.actor_opt.step(data, grad);
        obj
    }

    /// `L_π` at the normalised observations in `scratch.obs` (first `b` rows) and the data's
    /// actions `act[b, A]`, with the online critic 1, and its gradient with respect to the
    /// actor's parameters in the actor arena's `grad` (λ held constant). No parameter changes.
    fn actor_gradient(&mut self, act: &[f32], b: usize) -> ActorObjective {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let sc = &mut self.scratch;
        let obs = &sc.obs[..b * s];
        let pi = self.actor_net.forward(&self.actor.data, obs, b, &mut self.actor_cache);
        sc.pi[..b * a].copy_from_slice(pi);
        concat_rows(obs, s, &sc.pi, a, b, &mut sc.sa);
        let c1 = &mut self.critics[0];
        let q = self.critic_net.forward(&c1.arena.data, &sc.sa[..b * (s + a)], b, &mut c1.cache);
        let (dq, dpi) = (&mut sc.dq[0][..b], &mut sc.dpi[..b * a]);
        let obj = actor_objective(self.cfg.alpha, q, &sc.pi[..b * a], &act[..b * a], dq, dpi);
        let dsa = &mut sc.dsa[..b * (s + a)];
        self.critic_net.backward_input_only(&c1.arena.data, dq, &mut c1.cache, dsa);
        for r in 0..b {
            for j in 0..a {
                dpi[r * a + j] += dsa[r * (s + a) + s + j];
            }
        }
        self.actor.zero_grad();
        let (p, g) = self.actor.split();
        self.actor_net.backward(p, g, obs, dpi, &mut self.actor_cache, None);
        obj
    }

    /// After an actor step: Polyak `τ` on both target critics and on the target actor.
    fn polyak_targets(&mut self) {
        for c in &mut self.critics {
            sac_core::polyak_targets(&mut c.target.data, &c.arena.data, self.cfg.tau);
        }
        sac_core::polyak_targets(&mut self.actor_target.data, &self.actor.data, self.cfg.tau);
    }
}

impl crate::MemorylessPolicy for Td3Bc {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.cfg.act_dim
    }

    /// The deterministic action whatever `deterministic` says (TD3+BC evaluates it; no noise).
    fn act(&self, obs: &[f32], n: usize, _deterministic: bool, _rng: &mut Rng) -> Vec<f32> {
        self.deterministic_action(obs, n)
    }

    fn onnx_policy(&self) -> OnnxGraph {
        Td3Bc::onnx_policy(self)
    }

    fn updates(&self) -> u64 {
        self.updates
    }
}

#[cfg(test)]
mod onnx_eval;
#[cfg(test)]
mod tests;
