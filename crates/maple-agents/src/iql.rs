//! Implicit Q-Learning (Kostrikov, Nair & Levine, ICLR 2022): offline RL that never queries the
//! critics at actions outside the data. A value network `V` regresses onto an upper expectile
//! of the target critics at the data actions, the twin critics regress onto `r + γ(1 − d)V(s′)`,
//! and the actor is extracted by advantage-weighted regression onto the data actions.
//!
//! [`Iql::update`] reads in the reference code's order (IQLo `learner.py::_update_jit`,
//! /work/shared/spec/baselines.md §3), on one [`Batch`]:
//! 1. value: `u = min_k Q̄_k(s, a) − V(s)`, `L_V = mean |τ − 1[u < 0]|·u²` ([`expectile_loss`]),
//!    one Adam step on `V`;
//! 2. actor, with the **new** `V` and the target critics: `w = min(exp(β·(min_k Q̄_k(s, a) −
//!    V(s))), max_weight)` ([`advantage_weights`], detached), `L_π = −mean w·log π(a|s)` with
//!    `π = N(μ(s), σ²)`, `μ(s) = tanh(linear head)`, a state-independent `log σ` vector clamped
//!    to `[log_std_min, log_std_max]` ([`gaussian_log_prob`]); one Adam step at the cosine-decayed
//!    rate ([`cosine_lr`]);
//! 3. critics: `y = r + γ(1 − d)·V(s′)` (the new `V`; IQL has no target `V`), `L_Q = mean[(Q_1 −
//!    y)² + (Q_2 − y)²]`; one Adam per critic, which is exactly IQLo's single Adam over both
//!    (Adam is element-wise);
//! 4. Polyak averaging `Q̄ ← τ Q + (1 − τ) Q̄`.
//!
//! Every dense layer is initialised by [`IqlConfig::init`]: IQLo's orthogonal matrices with gain
//! √2 and zero biases by default ([`Init::Orthogonal`]), PyTorch's `nn.Linear` default
//! ([`Init::TorchLinear`]) as the option CORL's IQL takes. `log σ` starts at 0 as in IQLo.
//!
//! The driver transforms rewards and clips dataset actions (baselines.md §3, "rewards", "data")
//! before the batches reach [`Iql::update`]. Acting, the value functions and ONNX export live
//! in `iql/act.rs`; checkpoints and training states in `iql/io.rs`.
//!
//! ```
//! use maple_agents::iql::{Iql, IqlConfig};
//! use maple_agents::sac::Batch;
//! use maple_core::Rng;
//! let mut cfg = IqlConfig::new(3, 1);
//! cfg.hidden = vec![16, 16];
//! cfg.batch_size = 8;
//! let mut rng = Rng::new(0);
//! let mut iql = Iql::new(cfg, &mut rng).unwrap();
//! let mut batch = Batch::new(8, 3, 1);
//! batch.rew.fill(1.0);
//! let m = iql.update(&batch, &mut rng);
//! assert!(m.value_loss.is_finite() && m.weight_mean > 0.0);
//! assert_eq!(iql.updates(), 1);
//! ```

mod act;
mod io;
mod math;

pub use math::{
    advantage_weights, clamp_log_std, cosine_lr, expectile_loss, gaussian_log_prob,
    gaussian_log_prob_backward,
};

use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use maple_nn::rows::concat_rows;
use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, MlpCache, ParamArena, Slot, parallel};

use crate::sac::Batch;
use crate::sac_core;
use crate::twin::{Critic, regress_critic, twin_critics};

/// What can go wrong building, saving or loading an [`Iql`].
#[derive(Debug, thiserror::Error)]
pub enum IqlError {
    /// A configuration field cannot work.
    #[error("invalid IQL config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why, and what a valid value is.
        reason: String,
    },
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] maple_nn::NnError),
    /// Reading or writing a training-state file ([`Iql::save_state`]) failed, or the file is
    /// damaged, of another kind, or does not fit.
    #[error("IQL training state: {0}")]
    State(#[from] TensorFileError),
}

/// The [`maple_core::tensor_file::KIND_KEY`] of [`Iql::save_state`] files.
pub const STATE_KIND: &str = "iql_state";

/// IQL's hyper-parameters; [`IqlConfig::new`] gives IQLo's D4RL MuJoCo values (baselines.md
/// §3). Every field is validated by [`IqlConfig::validate`] before any network is built.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IqlConfig {
    /// Observation dimension `S`.
    pub obs_dim: usize,
    /// Action dimension `A` (actions live in `[−1, 1]^A`).
    pub act_dim: usize,
    /// Hidden widths (ReLU) of V, Q1, Q2 and the actor. §3: `[256, 256]` (IQLo `mujoco_config.hidden_dims`).
    pub hidden: Vec<usize>,
    /// Discount γ. §3: 0.99 (IQLo `mujoco_config.discount`).
    pub gamma: f32,
    /// Polyak rate of the target critics, every update. §3: 0.005 (IQLo `target_update`).
    pub tau: f32,
    /// Actor Adam learning rate before the cosine decay. §3: 3e-4 (IQLo `mujoco_config.py`).
    pub actor_lr: f32,
    /// Critic Adam learning rate (one Adam per critic). §3: 3e-4 (IQLo `mujoco_config.py`).
    pub critic_lr: f32,
    /// Value Adam learning rate. §3: 3e-4 (IQLo `mujoco_config.py`).
    pub value_lr: f32,
    /// Minibatch size of one update. §3: 256 (IQLo `train_offline.py` flags).
    pub batch_size: usize,
    /// Expectile τ of the value regression. §3: 0.7 for all locomotion tasks (IQLo `mujoco_config.expectile`).
    pub expectile: f32,
    /// Inverse temperature β of the advantage weights. §3: 3.0 (IQLo `mujoco_config.temperature`).
    pub beta: f32,
    /// Upper clip of the advantage weights. §3: 100 (CORL `EXP_ADV_MAX`; IQLo `actor.py::update`).
    pub max_weight: f32,
    /// Lower clamp of the actor's `log σ`. §3: −5 (IQLo `Learner.__init__`, `log_std_min`).
    pub log_std_min: f32,
    /// Upper clamp of the actor's `log σ`. §3: 2 (IQLo `policy.py`, `LOG_STD_MAX`).
    pub log_std_max: f32,
    /// Updates `T` of the actor lr's cosine decay to 0 ([`cosine_lr`]); `None` = constant lr.
    /// §3: `Some(1_000_000)`, the run's steps (IQLo `cosine_decay_schedule(−lr, max_steps)`).
    pub actor_lr_decay_updates: Option<u64>,
    /// The initialiser of every dense layer (actor, V, Q1, Q2; biases too). §3: orthogonal
    /// with gain √2, zero biases (IQLo `common.py::default_init`). A state written before the
    /// setting reads as [`Init::TorchLinear`], the initialiser it was built with.
    #[serde(default = "torch_linear")]
    pub init: Init,
}

/// IQLo's initialiser of every dense layer: orthogonal with gain √2, zero biases
/// (`common.py::default_init`), the default of [`IqlConfig::init`].
pub const REFERENCE_INIT: Init = Init::Orthogonal { gain: std::f32::consts::SQRT_2 };

/// The initialiser of IQL configurations written before [`IqlConfig::init`].
fn torch_linear() -> Init {
    Init::TorchLinear
}

impl IqlConfig {
    /// IQLo's D4RL MuJoCo defaults for an `obs_dim`-dimensional observation and `act_dim`
    /// actions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        IqlConfig {
            obs_dim,
            act_dim,
            hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            batch_size: 256,
            expectile: 0.7,
            beta: 3.0,
            max_weight: 100.0,
            log_std_min: -5.0,
            log_std_max: 2.0,
            actor_lr_decay_updates: Some(1_000_000),
            init: REFERENCE_INIT,
        }
    }

    /// Checks every field; the message says what to change.
    pub fn validate(&self) -> Result<(), IqlError> {
        let bad = |field: &'static str, reason: String| Err(IqlError::Config { field, reason });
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
        let rates = [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)];
        for (f, v) in rates.into_iter().chain([("value_lr", self.value_lr)]) {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("{v} must be positive and finite"));
            }
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        if !(self.expectile > 0.0 && self.expectile < 1.0) {
            return bad("expectile", format!("{} is outside (0, 1)", self.expectile));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return bad("beta", format!("{} must be finite and ≥ 0", self.beta));
        }
        if !(self.max_weight.is_finite() && self.max_weight > 0.0) {
            return bad("max_weight", format!("{} must be positive and finite", self.max_weight));
        }
        if self.log_std_min.partial_cmp(&self.log_std_max) != Some(std::cmp::Ordering::Less) {
            return bad("log_std_min", "must be below log_std_max".into());
        }
        if self.actor_lr_decay_updates == Some(0) {
            return bad("actor_lr_decay_updates", "Some(0): use None or a positive count".into());
        }
        Ok(())
    }
}

/// What one [`Iql::update`] measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IqlMetrics {
    /// Step 1's expectile loss `L_V` (before the step).
    pub value_loss: f32,
    /// Step 3's `L_Q = mean[(Q_1 − y)² + (Q_2 − y)²]` (before the step).
    pub critic_loss: f32,
    /// Step 2's `L_π = −mean w·log π(a|s)` (before the step).
    pub actor_loss: f32,
    /// Mean `min_k Q̄_k(s, a)` of the batch (the target critics at the data actions).
    pub q_mean: f32,
    /// Mean `V(s)` of the batch before the value step (IQLo `update_v`'s `v`).
    pub v_mean: f32,
    /// Mean advantage weight `w` of the actor step.
    pub weight_mean: f32,
    /// Mean advantage `min_k Q̄_k(s, a) − V(s)` of the actor step (with the new `V`).
    pub adv_mean: f32,
}

/// The IQL agent: value network, twin critics and their targets, the Gaussian actor, their
/// optimisers, and preallocated scratch.
pub struct Iql {
    cfg: IqlConfig,
    actor: ParamArena,
    actor_net: Mlp,
    log_std: Slot,
    actor_opt: Adam,
    actor_cache: MlpCache,
    value: ParamArena,
    value_net: Mlp,
    value_opt: Adam,
    value_cache: MlpCache,
    critic_net: Mlp,
    critics: [Critic; 2],
    updates: u64,
    scratch: Scratch,
}

/// Per-update buffers, sized from the batch size once.
struct Scratch {
    sa: Vec<f32>,
    q: [Vec<f32>; 2],
    q_min: Vec<f32>,
    u: Vec<f32>,
    du: Vec<f32>,
    adv: Vec<f32>,
    w: Vec<f32>,
    logp: Vec<f32>,
    dlogp: Vec<f32>,
    dmean: Vec<f32>,
    log_std: Vec<f32>,
    ls_pass: Vec<f32>,
    dlog_std: Vec<f32>,
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
}

impl Scratch {
    fn new(b: usize, s: usize, a: usize) -> Self {
        Scratch {
            sa: vec![0.0; b * (s + a)],
            q: [vec![0.0; b], vec![0.0; b]],
            q_min: vec![0.0; b],
            u: vec![0.0; b],
            du: vec![0.0; b],
            adv: vec![0.0; b],
            w: vec![0.0; b],
            logp: vec![0.0; b],
            dlogp: vec![0.0; b],
            dmean: vec![0.0; b * a],
            log_std: vec![0.0; a],
            ls_pass: vec![0.0; a],
            dlog_std: vec![0.0; a],
            y: vec![0.0; b],
            dq: [vec![0.0; b], vec![0.0; b]],
        }
    }
}

impl std::fmt::Debug for Iql {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Iql")
            .field("cfg", &self.cfg)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl Iql {
    /// Validates `cfg` and builds the networks ([`IqlConfig::init`], drawn in the order actor,
    /// V, Q1, Q2 from `rng`), `log σ = 0`, targets equal to the critics.
    pub fn new(cfg: IqlConfig, rng: &mut Rng) -> Result<Self, IqlError> {
        cfg.validate()?;
        let (s, a, b) = (cfg.obs_dim, cfg.act_dim, cfg.batch_size);
        let mlp = |arena: &mut ParamArena, name: &str, d_in: usize, d_out: usize, out| {
            let sizes: Vec<usize> = cfg.hidden.iter().copied().chain([d_out]).collect();
            Mlp::new(arena, name, d_in, &sizes, Activation::Relu, out)
        };
        let mut actor = ParamArena::new();
        let actor_net = mlp(&mut actor, "actor", s, a, Activation::Tanh);
        let log_std = actor.alloc("actor.log_std", &[a]);
        actor_net.init(&mut actor.data, cfg.init, rng);
        let mut value = ParamArena::new();
        let value_net = mlp(&mut value, "value", s, 1, Activation::Identity);
        value_net.init(&mut value.data, cfg.init, rng);
        let (critic_net, critics) =
            twin_critics(&cfg.hidden, s + a, cfg.critic_lr, b, cfg.init, rng);
        Ok(Iql {
            actor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), actor.len()),
            actor_cache: actor_net.cache(b),
            actor,
            actor_net,
            log_std,
            value_opt: Adam::new(AdamConfig::torch_adam(cfg.value_lr), value.len()),
            value_cache: value_net.cache(b),
            value,
            value_net,
            critic_net,
            critics,
            updates: 0,
            scratch: Scratch::new(b, s, a),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IqlConfig {
        &self.cfg
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The actor's parameters: the MLP (`actor.fc{i}.weight` `[out, in]` / `.bias`) and the
    /// raw, unclamped `actor.log_std` `[A]`.
    pub fn actor_params(&self) -> &ParamArena {
        &self.actor
    }

    /// The value network's parameters (`value.fc{i}.*`).
    pub fn value_params(&self) -> &ParamArena {
        &self.value
    }

    /// The actor's learning rate at the next update ([`cosine_lr`] at [`Iql::updates`]).
    pub fn actor_lr(&self) -> f32 {
        cosine_lr(self.cfg.actor_lr, self.updates, self.cfg.actor_lr_decay_updates)
    }

    /// One IQL update on `batch` (at most `batch_size` rows); see the module docs for the
    /// order. The update is deterministic: `rng` is not drawn from, and is taken only so every
    /// agent's update has the same shape.
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) -> IqlMetrics {
        let _ = rng;
        let b = batch.len;
        assert!(
            b > 0 && b <= self.cfg.batch_size,
            "batch of {b} rows, capacity {}",
            self.cfg.batch_size
        );
        let q_mean = self.target_q_min(batch);
        // 1. V towards the τ-expectile of min_k Q̄_k(s, a).
        let (value_loss, v_mean) = self.value_step(&batch.obs, b);
        // 2. Advantage-weighted regression of the actor, with the new V.
        let (actor_loss, weight_mean, adv_mean) = self.actor_step(batch);
        // 3. Critics towards r + γ(1 − d)V(s′), the new V.
        let critic_loss = self.critic_step(batch);
        // 4. Polyak averaging of the target critics.
        for c in &mut self.critics {
            sac_core::polyak_targets(&mut c.target.data, &c.arena.data, self.cfg.tau);
        }
        self.updates += 1;
        IqlMetrics { value_loss, critic_loss, actor_loss, q_mean, v_mean, weight_mean, adv_mean }
    }

    /// `min_k Q̄_k(s, a)` at the data actions into `scratch.q_min` (`scratch.sa` keeps `[s, a]`
    /// for step 3). Returns its batch mean.
    fn target_q_min(&mut self, batch: &Batch) -> f32 {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let sc = &mut self.scratch;
        concat_rows(&batch.obs, s, &batch.act, a, b, &mut sc.sa);
        let sa = &sc.sa[..b * (s + a)];
        let net = &self.critic_net;
        let [c1, c2] = &mut self.critics;
        let [q1, q2] = &mut sc.q;
        parallel::join(
            || q1[..b].copy_from_slice(net.forward(&c1.target.data, sa, b, &mut c1.cache)),
            || q2[..b].copy_from_slice(net.forward(&c2.target.data, sa, b, &mut c2.cache)),
        );
        let mut sum = 0.0f32;
        for i in 0..b {
            sc.q_min[i] = sac_core::twin_min(q1[i], q2[i]);
            sum += sc.q_min[i];
        }
        sum / b as f32
    }

    /// Step 1: `u = min_k Q̄_k(s, a) − V(s)`, the expectile loss, one Adam step on V. Returns
    /// `(L_V, mean V(s))` before the step.
    fn value_step(&mut self, obs: &[f32], b: usize) -> (f32, f32) {
        let sc = &mut self.scratch;
        let v = self.value_net.forward(&self.value.data, obs, b, &mut self.value_cache);
        let v_mean = v.iter().sum::<f32>() / b as f32;
        for ((u, &q), &v) in sc.u[..b].iter_mut().zip(&sc.q_min[..b]).zip(v) {
            *u = q - v;
        }
        let value_loss = expectile_loss(&sc.u[..b], self.cfg.expectile, &mut sc.du[..b]);
        // ∂L/∂V = −∂L/∂u.
        sc.du[..b].iter_mut().for_each(|d| *d = -*d);
        self.value.zero_grad();
        let (p, g) = self.value.split();
        self.value_net.backward(p, g, obs, &sc.du[..b], &mut self.value_cache, None);
        let ParamArena { data, grad, .. } = &mut self.value;
        self.value_opt.step(data, grad);
        (value_loss, v_mean)
    }

    /// Step 2: advantages with the new V, their weights, the actor's gradient
    /// ([`Self::actor_gradient`]) and one Adam step at [`cosine_lr`]. Returns `(L_π, mean w,
    /// mean advantage)`.
    fn actor_step(&mut self, batch: &Batch) -> (f32, f32, f32) {
        let b = batch.len;
        let sc = &mut self.scratch;
        let v = self.value_net.forward(&self.value.data, &batch.obs, b, &mut self.value_cache);
        let mut adv_sum = 0.0f32;
        for ((adv, &q), &v) in sc.adv[..b].iter_mut().zip(&sc.q_min[..b]).zip(v) {
            *adv = q - v;
            adv_sum += *adv;
        }
        let cfg = &self.cfg;
        advantage_weights(&sc.adv[..b], cfg.beta, cfg.max_weight, &mut sc.w[..b]);
        let weight_mean = sc.w[..b].iter().sum::<f32>() / b as f32;
        let actor_loss = self.actor_gradient(&batch.obs, &batch.act, b);
        self.actor_opt.cfg.lr = self.actor_lr();
        let ParamArena { data, grad, .. } = &mut self.actor;
        self.actor_opt.step(data, grad);
        (actor_loss, weight_mean, adv_sum / b as f32)
    }

    /// `L_π = −mean_i w_i·log π(a_i|s_i)` with the weights in `scratch.w`, and its gradient in
    /// the actor's arena (the MLP through `μ = tanh(·)`, and `log σ` where it is not clamped).
    /// Returns `L_π`.
    fn actor_gradient(&mut self, obs: &[f32], act: &[f32], b: usize) -> f32 {
        let a = self.cfg.act_dim;
        let sc = &mut self.scratch;
        let (lo, hi) = (self.cfg.log_std_min, self.cfg.log_std_max);
        clamp_log_std(self.actor.view(self.log_std), lo, hi, &mut sc.log_std, &mut sc.ls_pass);
        let mean = self.actor_net.forward(&self.actor.data, obs, b, &mut self.actor_cache);
        let (act, logp) = (&act[..b * a], &mut sc.logp[..b]);
        gaussian_log_prob(mean, &sc.log_std, act, logp);
        let inv_b = 1.0 / b as f32;
        let mut weighted = 0.0f32;
        for ((d, &w), &lp) in sc.dlogp[..b].iter_mut().zip(&sc.w[..b]).zip(&*logp) {
            weighted += w * lp;
            *d = -w * inv_b;
        }
        let dmean = &mut sc.dmean[..b * a];
        gaussian_log_prob_backward(mean, &sc.log_std, act, &sc.dlogp[..b], dmean, &mut sc.dlog_std);
        self.actor.zero_grad();
        let (p, g) = self.actor.split();
        self.actor_net.backward(p, g, obs, &sc.dmean[..b * a], &mut self.actor_cache, None);
        let g_ls = self.log_std.of_mut(&mut self.actor.grad);
        for ((g, &d), &pass) in g_ls.iter_mut().zip(&sc.dlog_std).zip(&sc.ls_pass) {
            *g = d * pass;
        }
        -weighted * inv_b
    }

    /// Step 3: `y = r + γ(1 − d)·V(s′)` with the new V, each critic regressed on it at `(s, a)`
    /// (in parallel, one Adam each). Returns `L_Q`, the sum of the two mean squared errors.
    fn critic_step(&mut self, batch: &Batch) -> f32 {
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let sc = &mut self.scratch;
        let vn =
            self.value_net.forward(&self.value.data, &batch.next_obs, b, &mut self.value_cache);
        let gamma = self.cfg.gamma;
        for (i, (y, &v)) in sc.y[..b].iter_mut().zip(vn).enumerate() {
            *y = batch.rew[i] + gamma * (1.0 - batch.done[i]) * v;
        }
        let (net, sa, y) = (&self.critic_net, &sc.sa[..b * (s + a)], &sc.y[..b]);
        let [c1, c2] = &mut self.critics;
        let [d1, d2] = &mut sc.dq;
        let ((l1, _), (l2, _)) = parallel::join(
            || regress_critic(c1, net, sa, y, &mut d1[..b]),
            || regress_critic(c2, net, sa, y, &mut d2[..b]),
        );
        l1 + l2
    }
}

#[cfg(test)]
mod tests;
