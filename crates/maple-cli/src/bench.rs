//! The engine benchmark workloads: the four steps of docs/REFERENCES.md R8 with exactly
//! those shapes. The SAC update, the context-SAC update and the ensemble training step run the
//! shipped code (`maple_agents::sac::Sac::update`, `maple_agents::ContextSac::update`,
//! `maple_dynamics::EnsembleTrainer::step`, `maple_dynamics::Ensemble::predict_into`); the GRU
//! BPTT is built from `maple-nn` primitives. `bench/pytorch_reference.py` runs the same
//! four steps in PyTorch; `maple bench --pytorch PYTHON` runs both side by side. The offline
//! baselines' updates at `sac_update`'s shapes (TD3+BC, IQL, CQL, COMBO, MOBILE) are in
//! `bench/baselines.rs`.

mod baselines;

use maple_agents::context_sac::{ContextSac, ContextSacConfig};
use maple_agents::sac::{Batch, Sac, SacConfig};
use maple_core::Rng;
use maple_data::{PoolDims, SequenceBatch};
use maple_dynamics::{DynamicsConfig, Ensemble, EnsembleTrainer, Index, Prediction};
use maple_nn::{
    Activation, Adam, AdamConfig, Gru, GruCache, Init, Linear, Mlp, MlpCache, ParamArena, loss,
};

/// One benchmark workload: something that can take one timed step.
pub trait Workload {
    /// Stable name shared with the PyTorch script.
    #[allow(dead_code)]
    fn name(&self) -> &'static str;
    /// One step (an update, or one inference pass). Returns a loss or checksum so the work
    /// cannot be optimised away and the run can be sanity-checked.
    fn step(&mut self) -> f32;
}

fn randn(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.normal() * scale).collect()
}

// ---------------------------------------------------------------------------------------------
// 1. SAC update: obs 17, act 6, actor and twin critics [256, 256], batch 256, Adam — the shipped
// `maple_agents::sac::Sac::update`.

/// One shipped SAC update ([`Sac::update`]: critic, actor, temperature, Polyak) at MuJoCo shapes
/// on a fixed random batch.
pub struct SacUpdate {
    agent: Sac,
    batch: Batch,
    rng: Rng,
}

impl SacUpdate {
    /// Builds the agent and a fixed random batch.
    pub fn new(seed: u64) -> Self {
        let (s, a, b) = (17, 6, 256);
        let mut rng = Rng::new(seed);
        let mut cfg = SacConfig::new(s, a);
        // `bench/pytorch_reference.py` clamps log σ to [−5, 2].
        cfg.log_std_min = -5.0;
        let agent = Sac::new(cfg, &mut rng).expect("the reference SAC config is valid");
        let batch = random_batch(&mut rng, b, s, a);
        SacUpdate { agent, batch, rng }
    }
}

/// A fixed random batch of `b` rows: standard normal observations, next observations and
/// rewards, uniform actions in [−1, 1], 5 % terminal (drawn in the order obs, act, rew, done,
/// next obs).
fn random_batch(rng: &mut Rng, b: usize, s: usize, a: usize) -> Batch {
    let mut batch = Batch::new(b, s, a);
    batch.obs = randn(rng, b * s, 1.0);
    batch.act = (0..b * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    batch.rew = randn(rng, b, 1.0);
    batch.done = (0..b).map(|_| if rng.uniform() < 0.05 { 1.0 } else { 0.0 }).collect();
    batch.next_obs = randn(rng, b * s, 1.0);
    batch
}

impl Workload for SacUpdate {
    fn name(&self) -> &'static str {
        "sac_update"
    }

    fn step(&mut self) -> f32 {
        let m = self.agent.update(&self.batch, &mut self.rng);
        m.qf1_loss + m.qf2_loss
    }
}

// ---------------------------------------------------------------------------------------------
// 1b. Context-SAC update: MAPLE's agent at the MAPLE bench's Hopper shapes (obs 11, act 3, GRU
// 128, embedding 16, [256, 256]) on 256 fully valid windows × 10 — the shipped
// `maple_agents::context_sac::ContextSac::update`.

/// One shipped context-SAC update ([`ContextSac::update`]) on a fixed random
/// [`SequenceBatch`].
pub struct ContextSacUpdate {
    agent: ContextSac,
    batch: SequenceBatch,
    rng: Rng,
}

impl ContextSacUpdate {
    /// Builds the agent (the reference config at Hopper's dimensions, Q-target clip ±1000) and
    /// a fixed random batch of 256 windows × 10, every entry valid.
    pub fn new(seed: u64) -> Self {
        let (s, a, rows, h) = (11, 3, 256, 10);
        let mut rng = Rng::new(seed);
        let mut cfg = ContextSacConfig::new(s, a);
        (cfg.batch_rows, cfg.horizon) = (rows, h);
        cfg.q_target_bounds = Some((-1000.0, 1000.0));
        let hd = cfg.rnn_hidden;
        let agent = ContextSac::new(cfg, &mut rng).expect("the reference context SAC config");
        let dims = PoolDims { obs_dim: s, act_dim: a, horizon: h, hidden: hd };
        let mut batch = SequenceBatch::new(dims, rows);
        batch.observations = randn(&mut rng, rows * h * s, 1.0);
        batch.actions = (0..rows * h * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        batch.last_actions = (0..rows * h * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        batch.rewards = randn(&mut rng, rows * h, 1.0);
        batch.next_observations = randn(&mut rng, rows * h * s, 1.0);
        batch.policy_hidden = randn(&mut rng, rows * hd, 0.5);
        batch.value_hidden = randn(&mut rng, rows * hd, 0.5);
        batch.valid.fill(1.0);
        ContextSacUpdate { agent, batch, rng }
    }
}

impl Workload for ContextSacUpdate {
    fn name(&self) -> &'static str {
        "context_sac_update"
    }

    fn step(&mut self) -> f32 {
        let m = self.agent.update(&self.batch, &mut self.rng).expect("the batch fits the agent");
        m.qf1_loss + m.qf2_loss
    }
}

// ---------------------------------------------------------------------------------------------
// 2. GRU(40→128) BPTT, T = 10, batch 256, + Linear(128→16) tanh + MLP [256, 256] → 1, Adam.

/// Truncated BPTT through a GRU context extractor with an embedding and an MLP head.
pub struct GruBptt {
    arena: ParamArena,
    gru: Gru,
    emb: Linear,
    head: Mlp,
    opt: Adam,
    batch: usize,
    steps: usize,
    x: Vec<f32>,
    target: Vec<f32>,
    gru_cache: GruCache,
    head_cache: MlpCache,
    y: Vec<f32>,
    z: Vec<f32>,
    dout: Vec<f32>,
    dz: Vec<f32>,
    dy: Vec<f32>,
}

impl GruBptt {
    /// Builds the networks and a fixed random batch.
    pub fn new(seed: u64) -> Self {
        let (b, t, i, h) = (256, 10, 40, 128);
        let mut rng = Rng::new(seed);
        let mut arena = ParamArena::new();
        let gru = Gru::new(&mut arena, "gru", i, h);
        let emb = Linear::new(&mut arena, "emb", h, 16);
        let head = Mlp::new(
            &mut arena,
            "head",
            16,
            &[256, 256, 1],
            Activation::Relu,
            Activation::Identity,
        );
        gru.init_torch_default(&mut arena.data, &mut rng);
        emb.init(&mut arena.data, Init::TorchLinear, &mut rng);
        head.init(&mut arena.data, Init::TorchLinear, &mut rng);
        let opt = Adam::new(AdamConfig::torch_adam(3e-4), arena.len());
        GruBptt {
            gru_cache: gru.cache(b, t),
            head_cache: head.cache(b * t),
            arena,
            gru,
            emb,
            head,
            opt,
            batch: b,
            steps: t,
            x: randn(&mut rng, b * t * i, 1.0),
            target: randn(&mut rng, b * t, 1.0),
            y: vec![0.0; b * t * h],
            z: vec![0.0; b * t * 16],
            dout: vec![0.0; b * t],
            dz: vec![0.0; b * t * 16],
            dy: vec![0.0; b * t * h],
        }
    }
}

impl Workload for GruBptt {
    fn name(&self) -> &'static str {
        "gru_bptt"
    }

    fn step(&mut self) -> f32 {
        let (b, t) = (self.batch, self.steps);
        let n = b * t;
        self.arena.zero_grad();
        let p = &self.arena.data;
        self.gru.forward(p, &self.x, None, None, b, t, &mut self.y, &mut self.gru_cache);
        self.emb.forward(p, &self.y, n, &mut self.z);
        Activation::Tanh.forward_inplace(&mut self.z);
        let out = self.head.forward(p, &self.z, n, &mut self.head_cache);
        let l = loss::mse(out, &self.target, None, &mut self.dout);
        let (p, g) = self.arena.split();
        self.head.backward(p, g, &self.z, &self.dout, &mut self.head_cache, Some(&mut self.dz));
        Activation::Tanh.backward_inplace(&self.z, &mut self.dz);
        self.emb.backward(p, g, &self.y, &self.dz, n, Some(&mut self.dy));
        self.gru.backward(p, g, &self.x, &self.dy, None, &mut self.gru_cache, None, None);
        let ParamArena { data, grad, .. } = &mut self.arena;
        self.opt.step(data, grad);
        l
    }
}

// ---------------------------------------------------------------------------------------------
// 3./4. The probabilistic dynamics ensemble: 4 × 200 swish, separate mean and log-variance heads,
// learned soft log-variance bounds, the reference NLL and per-layer L2 decay, Adam 1e-3.

/// One training step of the ensemble (every member its own 256 rows): the shipped
/// [`EnsembleTrainer::step`], the minibatch step `maple_dynamics::fit` repeats.
pub struct EnsembleTrain {
    trainer: EnsembleTrainer,
    x: Vec<f32>,
    y: Vec<f32>,
    rows: Vec<Vec<Index>>,
    batch: usize,
}

impl EnsembleTrain {
    /// 7 members, inputs 23 (17 + 6), outputs 18 (reward + 17), batch 256 each.
    pub fn new(seed: u64) -> Self {
        Self::with_shape(7, 256, 23, 200, 18, seed)
    }

    /// `members` × (in → `hidden` ×4 → `out`) with `batch` rows per member; `out` = 1 + S
    /// (reward and state change) for `in` = S + A.
    pub fn with_shape(
        members: usize,
        batch: usize,
        in_dim: usize,
        hidden: usize,
        out: usize,
        seed: u64,
    ) -> Self {
        let (e, b, i, o) = (members, batch, in_dim, out);
        let cfg = DynamicsConfig {
            members: e,
            elites: maple_dynamics::default_elites(e),
            hidden_units: hidden,
            hidden_layers: 4,
            batch_size: b,
            seed,
            ..DynamicsConfig::default()
        };
        let s = o - 1;
        let trainer =
            EnsembleTrainer::new(&cfg, s, i - s, b).expect("the bench's dynamics config is valid");
        let mut rng = Rng::new(seed ^ 0xDA7A);
        // Member k trains on its own rows k·b .. (k + 1)·b.
        let rows = (0..e).map(|k| (k * b..(k + 1) * b).map(|r| r as Index).collect()).collect();
        EnsembleTrain {
            trainer,
            x: randn(&mut rng, e * b * i, 1.0),
            y: randn(&mut rng, e * b * o, 1.0),
            rows,
            batch: b,
        }
    }
}

impl Workload for EnsembleTrain {
    fn name(&self) -> &'static str {
        "ensemble_train"
    }

    fn step(&mut self) -> f32 {
        let losses = self.trainer.step(&self.x, &self.y, &self.rows, 0..self.batch);
        losses.iter().sum()
    }
}

/// The shipped ensemble inference ([`Ensemble::predict_into`], what a model rollout calls):
/// every member on the same rows, the scaler applied, blocked into cache-resident tasks by
/// `maple-dynamics`, on an ensemble initialised as the fit initialises it.
pub struct EnsemblePredict {
    ensemble: Ensemble,
    rows: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    pred: Prediction,
}

impl EnsemblePredict {
    /// `members` members with `obs_dim + act_dim → 200×4 → 1 + obs_dim`, on `rows` rows.
    pub fn new(members: usize, obs_dim: usize, act_dim: usize, rows: usize, seed: u64) -> Self {
        let cfg = DynamicsConfig {
            members,
            elites: maple_dynamics::default_elites(members),
            seed,
            ..DynamicsConfig::default()
        };
        let ensemble = maple_dynamics::testing::initialised(&cfg, obs_dim, act_dim)
            .expect("the bench's ensemble shape is valid");
        let mut rng = Rng::new(seed ^ 0x1F);
        EnsemblePredict {
            ensemble,
            rows,
            obs: randn(&mut rng, rows * obs_dim, 1.0),
            act: randn(&mut rng, rows * act_dim, 1.0),
            pred: Prediction::with_capacity(members, rows, obs_dim + act_dim, 1 + obs_dim),
        }
    }
}

impl Workload for EnsemblePredict {
    fn name(&self) -> &'static str {
        if self.ensemble.members() == 20 { "ensemble20_infer" } else { "ensemble_infer" }
    }

    fn step(&mut self) -> f32 {
        self.ensemble
            .predict_into(&self.obs, &self.act, self.rows, &mut self.pred)
            .expect("the bench's inputs have the ensemble's widths");
        let last = self.pred.member_logvar(self.ensemble.members() - 1);
        self.pred.member_mean(0)[0] + last[last.len() - 1]
    }
}

/// One training epoch of a 20-member Hopper-shaped ensemble (obs 11 + act 3 → 12 outputs) on
/// 200,000 rows in minibatches of 256 per member.
pub struct Ensemble20Epoch {
    inner: EnsembleTrain,
    steps_per_epoch: usize,
}

impl Ensemble20Epoch {
    /// Builds the 20-member network and data for one minibatch.
    pub fn new(seed: u64) -> Self {
        let inner = EnsembleTrain::with_shape(20, 256, 14, 200, 12, seed);
        Ensemble20Epoch { inner, steps_per_epoch: 200_000usize.div_ceil(256) }
    }
}

impl Workload for Ensemble20Epoch {
    fn name(&self) -> &'static str {
        "ensemble20_epoch"
    }
    fn step(&mut self) -> f32 {
        let mut l = 0.0;
        for _ in 0..self.steps_per_epoch {
            l = self.inner.step();
        }
        l
    }
}

/// Every workload by name, in the order of docs/REFERENCES.md R8 (the default four), then the
/// extra ones, then the offline baselines' updates (`bench/baselines.rs`).
pub const NAMES: [&str; 12] = [
    "sac_update",
    "gru_bptt",
    "ensemble_train",
    "ensemble_infer",
    "ensemble20_infer",
    "ensemble20_epoch",
    "context_sac_update",
    "td3bc_update",
    "iql_update",
    "cql_update",
    "combo_update",
    "mobile_update",
];

/// Builds a workload by name.
pub fn make(name: &str, seed: u64) -> Option<Box<dyn Workload>> {
    Some(match name {
        "sac_update" => Box::new(SacUpdate::new(seed)),
        "gru_bptt" => Box::new(GruBptt::new(seed)),
        "ensemble_train" => Box::new(EnsembleTrain::new(seed)),
        "ensemble_infer" => Box::new(EnsemblePredict::new(7, 17, 6, 50_000, seed)),
        "ensemble20_infer" => Box::new(EnsemblePredict::new(20, 11, 3, 50_000, seed)),
        "ensemble20_epoch" => Box::new(Ensemble20Epoch::new(seed)),
        "context_sac_update" => Box::new(ContextSacUpdate::new(seed)),
        "td3bc_update" => Box::new(baselines::Td3BcUpdate::new(seed)),
        "iql_update" => Box::new(baselines::IqlUpdate::new(seed)),
        "cql_update" => Box::new(baselines::ConservativeUpdate::cql(seed)),
        "combo_update" => Box::new(baselines::ConservativeUpdate::combo(seed)),
        "mobile_update" => Box::new(baselines::MobileUpdate::new(seed)),
        _ => return None,
    })
}
