//! The engine benchmark workloads: the four steps of `shared/spec/platform.md` §3 with exactly
//! those shapes, built from `maple-nn` primitives. `bench/pytorch_reference.py` runs the same
//! four steps in PyTorch; `maple bench --pytorch PYTHON` runs both side by side.

use maple_core::Rng;
use maple_nn::rows::concat_rows;
use maple_nn::{
    Activation, Adam, AdamConfig, EnsembleLinear, GaussianCache, GaussianHeadConfig, Gru, GruCache,
    Init, Linear, Mlp, MlpCache, ParamArena, TanhGaussian, loss, polyak,
};
use rayon::prelude::*;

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
// 1. SAC update: obs 17, act 6, actor and twin critics [256, 256], batch 256, Adam.

struct Critic {
    arena: ParamArena,
    net: Mlp,
    target: ParamArena,
    opt: Adam,
    cache: MlpCache,
}

/// SAC's update (critic, actor, temperature, Polyak) at MuJoCo shapes.
pub struct SacUpdate {
    obs_dim: usize,
    act_dim: usize,
    batch: usize,
    gamma: f32,
    tau: f32,
    target_entropy: f32,
    actor: ParamArena,
    actor_net: Mlp,
    actor_opt: Adam,
    actor_cache: MlpCache,
    head: TanhGaussian,
    head_cache: GaussianCache,
    critics: [Critic; 2],
    log_alpha: f32,
    alpha_opt: Adam,
    rng: Rng,
    // batch data
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    done: Vec<f32>,
    next_obs: Vec<f32>,
    // scratch
    mean: Vec<f32>,
    log_std: Vec<f32>,
    eps: Vec<f32>,
    a_pi: Vec<f32>,
    logp: Vec<f32>,
    sa: Vec<f32>,
    y: Vec<f32>,
    dq: [Vec<f32>; 2],
    dsa: [Vec<f32>; 2],
    dmean: Vec<f32>,
    dlog_std: Vec<f32>,
    dout: Vec<f32>,
    q: [Vec<f32>; 2],
    da: Vec<f32>,
    dlogp: Vec<f32>,
}

impl SacUpdate {
    /// Builds the networks and a fixed random batch.
    pub fn new(seed: u64) -> Self {
        let (s, a, b) = (17, 6, 256);
        let mut rng = Rng::new(seed);
        let mut actor = ParamArena::new();
        let actor_net = Mlp::new(
            &mut actor,
            "actor",
            s,
            &[256, 256, 2 * a],
            Activation::Relu,
            Activation::Identity,
        );
        actor_net.init(&mut actor.data, Init::TorchLinear, &mut rng);
        let mk_critic = |rng: &mut Rng, name: &str| {
            let mut arena = ParamArena::new();
            let net = Mlp::new(
                &mut arena,
                name,
                s + a,
                &[256, 256, 1],
                Activation::Relu,
                Activation::Identity,
            );
            net.init(&mut arena.data, Init::TorchLinear, rng);
            let target = arena.clone();
            let opt = Adam::new(AdamConfig::torch_adam(3e-4), arena.len());
            let cache = net.cache(b);
            Critic { arena, net, target, opt, cache }
        };
        let critics = [mk_critic(&mut rng, "q1"), mk_critic(&mut rng, "q2")];
        let actor_opt = Adam::new(AdamConfig::torch_adam(3e-4), actor.len());
        let actor_cache = actor_net.cache(b);
        let obs = randn(&mut rng, b * s, 1.0);
        let act = (0..b * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
        let rew = randn(&mut rng, b, 1.0);
        let done = (0..b).map(|_| if rng.uniform() < 0.05 { 1.0 } else { 0.0 }).collect();
        let next_obs = randn(&mut rng, b * s, 1.0);
        SacUpdate {
            obs_dim: s,
            act_dim: a,
            batch: b,
            gamma: 0.99,
            tau: 0.005,
            target_entropy: -(a as f32),
            actor,
            actor_net,
            actor_opt,
            actor_cache,
            head: TanhGaussian(GaussianHeadConfig {
                log_std_min: -5.0,
                log_std_max: 2.0,
                mean_clip: None,
            }),
            head_cache: GaussianCache::new(b, a),
            critics,
            log_alpha: 0.0,
            alpha_opt: Adam::new(AdamConfig::torch_adam(3e-4), 1),
            rng,
            obs,
            act,
            rew,
            done,
            next_obs,
            mean: vec![0.0; b * a],
            log_std: vec![0.0; b * a],
            eps: vec![0.0; b * a],
            a_pi: vec![0.0; b * a],
            logp: vec![0.0; b],
            sa: vec![0.0; b * (s + a)],
            y: vec![0.0; b],
            dq: [vec![0.0; b], vec![0.0; b]],
            dsa: [vec![0.0; b * (s + a)], vec![0.0; b * (s + a)]],
            dmean: vec![0.0; b * a],
            dlog_std: vec![0.0; b * a],
            dout: vec![0.0; b * 2 * a],
            q: [vec![0.0; b], vec![0.0; b]],
            da: vec![0.0; b * a],
            dlogp: vec![0.0; b],
        }
    }

    /// Runs the actor on `obs` and samples a squashed action into `a_pi` / `logp`.
    fn policy_sample(&mut self, next: bool) {
        let (a, b) = (self.act_dim, self.batch);
        let obs = if next { &self.next_obs } else { &self.obs };
        let out = self.actor_net.forward(&self.actor.data, obs, b, &mut self.actor_cache);
        for r in 0..b {
            self.mean[r * a..(r + 1) * a].copy_from_slice(&out[r * 2 * a..r * 2 * a + a]);
            self.log_std[r * a..(r + 1) * a].copy_from_slice(&out[r * 2 * a + a..(r + 1) * 2 * a]);
        }
        self.rng.fill_normal(&mut self.eps);
        self.head.sample(
            &self.mean,
            &self.log_std,
            &self.eps,
            b,
            &mut self.a_pi,
            &mut self.logp,
            &mut self.head_cache,
        );
    }
}

impl Workload for SacUpdate {
    fn name(&self) -> &'static str {
        "sac_update"
    }

    fn step(&mut self) -> f32 {
        let (s, a, b) = (self.obs_dim, self.act_dim, self.batch);
        let alpha = self.log_alpha.exp();
        // (a) Bellman target y = r + γ(1 − d)(min_j Q̄_j(s', a') − α log π(a'|s')).
        self.policy_sample(true);
        concat_rows(&self.next_obs, s, &self.a_pi, a, b, &mut self.sa);
        let sa = &self.sa;
        let [c1, c2] = &mut self.critics;
        let [q1, q2] = &mut self.q;
        rayon::join(
            || q1.copy_from_slice(c1.net.forward(&c1.target.data, sa, b, &mut c1.cache)),
            || q2.copy_from_slice(c2.net.forward(&c2.target.data, sa, b, &mut c2.cache)),
        );
        for i in 0..b {
            let v = q1[i].min(q2[i]) - alpha * self.logp[i];
            self.y[i] = self.rew[i] + self.gamma * (1.0 - self.done[i]) * v;
        }
        // (b) Critic regression on (s, a), both critics in parallel.
        concat_rows(&self.obs, s, &self.act, a, b, &mut self.sa);
        let (sa, y) = (&self.sa, &self.y);
        let [d1, d2] = &mut self.dq;
        let critic_step = |c: &mut Critic, dq: &mut Vec<f32>| {
            c.arena.zero_grad();
            let q = c.net.forward(&c.arena.data, sa, b, &mut c.cache);
            let l = loss::mse(q, y, None, dq);
            let (p, g) = c.arena.split();
            c.net.backward(p, g, sa, dq, &mut c.cache, None);
            let ParamArena { data, grad, .. } = &mut c.arena;
            c.opt.step(data, grad);
            l
        };
        let (l1, l2) = rayon::join(|| critic_step(c1, d1), || critic_step(c2, d2));
        // (c) Actor: minimise E[α log π(ã|s) − min_j Q_j(s, ã)].
        self.policy_sample(false);
        concat_rows(&self.obs, s, &self.a_pi, a, b, &mut self.sa);
        let sa = &self.sa;
        let [c1, c2] = &mut self.critics;
        let [q1, q2] = &mut self.q;
        let [d1, d2] = &mut self.dq;
        rayon::join(
            || q1.copy_from_slice(c1.net.forward(&c1.arena.data, sa, b, &mut c1.cache)),
            || q2.copy_from_slice(c2.net.forward(&c2.arena.data, sa, b, &mut c2.cache)),
        );
        let mut actor_loss = 0.0;
        for i in 0..b {
            let first = q1[i] <= q2[i];
            actor_loss += (alpha * self.logp[i] - q1[i].min(q2[i])) / b as f32;
            d1[i] = if first { -1.0 / b as f32 } else { 0.0 };
            d2[i] = if first { 0.0 } else { -1.0 / b as f32 };
        }
        let [x1, x2] = &mut self.dsa;
        rayon::join(
            || c1.net.backward_input_only(&c1.arena.data, d1, &mut c1.cache, x1),
            || c2.net.backward_input_only(&c2.arena.data, d2, &mut c2.cache, x2),
        );
        for r in 0..b {
            for j in 0..a {
                let k = r * (s + a) + s + j;
                self.da[r * a + j] = x1[k] + x2[k];
            }
        }
        self.dlogp.fill(alpha / b as f32);
        self.head.backward(
            Some(&self.da),
            Some(&self.dlogp),
            &self.head_cache,
            &mut self.dmean,
            &mut self.dlog_std,
        );
        for r in 0..b {
            self.dout[r * 2 * a..r * 2 * a + a].copy_from_slice(&self.dmean[r * a..(r + 1) * a]);
            self.dout[r * 2 * a + a..(r + 1) * 2 * a]
                .copy_from_slice(&self.dlog_std[r * a..(r + 1) * a]);
        }
        self.actor.zero_grad();
        let (p, g) = self.actor.split();
        self.actor_net.backward(p, g, &self.obs, &self.dout, &mut self.actor_cache, None);
        let ParamArena { data, grad, .. } = &mut self.actor;
        self.actor_opt.step(data, grad);
        // (d) Temperature: ∂/∂log α of −E[log α (log π + H̄)].
        let g_alpha = -self.logp.iter().map(|&l| l + self.target_entropy).sum::<f32>() / b as f32;
        let mut la = [self.log_alpha];
        self.alpha_opt.step(&mut la, &[g_alpha]);
        self.log_alpha = la[0];
        // (e) Polyak averaging of the target critics.
        for c in &mut self.critics {
            polyak(&mut c.target.data, &c.arena.data, self.tau);
        }
        l1 + l2 + actor_loss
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

/// The ensemble network used by workloads 3 and 4.
pub struct EnsembleNet {
    /// Parameters of every member, plus the shared log-variance bounds.
    pub arena: ParamArena,
    /// Hidden layers.
    pub hidden: Vec<EnsembleLinear>,
    /// Mean head.
    pub mean: EnsembleLinear,
    /// Log-variance head.
    pub logvar: EnsembleLinear,
    /// `[out]` upper bound.
    pub max_lv: maple_nn::Slot,
    /// `[out]` lower bound.
    pub min_lv: maple_nn::Slot,
    /// Weight decay per hidden layer, then mean head, then variance head.
    pub decay: Vec<f32>,
}

impl EnsembleNet {
    /// `members` × (in → 200 ×4 swish → mean/logvar heads of `out`).
    pub fn new(members: usize, in_dim: usize, hidden: usize, out: usize, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut arena = ParamArena::new();
        let mut layers = Vec::new();
        let mut d = in_dim;
        for l in 0..4 {
            layers.push(EnsembleLinear::new(&mut arena, &format!("h{l}"), members, d, hidden));
            d = hidden;
        }
        let mean = EnsembleLinear::new(&mut arena, "mean", members, hidden, out);
        let logvar = EnsembleLinear::new(&mut arena, "logvar", members, hidden, out);
        for l in layers.iter().chain([&mean, &logvar]) {
            l.init(&mut arena.data, Init::TruncatedNormalFanIn, &mut rng);
        }
        let max_lv = arena.alloc("max_logvar", &[out]);
        let min_lv = arena.alloc("min_logvar", &[out]);
        arena.view_mut(max_lv).fill(0.5);
        arena.view_mut(min_lv).fill(-10.0);
        EnsembleNet {
            arena,
            hidden: layers,
            mean,
            logvar,
            max_lv,
            min_lv,
            decay: vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4, 1e-4],
        }
    }

    /// Members.
    pub fn members(&self) -> usize {
        self.mean.members
    }
}

/// One training step of the ensemble (every member its own 256 rows).
pub struct EnsembleTrain {
    net: EnsembleNet,
    opt: Adam,
    batch: usize,
    x: Vec<f32>,
    y: Vec<f32>,
    pre: Vec<Vec<f32>>,
    post: Vec<Vec<f32>>,
    mu: Vec<f32>,
    raw: Vec<f32>,
    lv: Vec<f32>,
    dmu: Vec<f32>,
    dlv: Vec<f32>,
    draw: Vec<f32>,
    dh: Vec<f32>,
    dh2: Vec<f32>,
    dpre: Vec<f32>,
}

impl EnsembleTrain {
    /// 7 members, inputs 23 (17 + 6), outputs 18 (reward + 17), batch 256 each.
    pub fn new(seed: u64) -> Self {
        Self::with_shape(7, 256, 23, 200, 18, seed)
    }

    /// `members` × (in → `hidden` ×4 → `out`) with `batch` rows per member.
    pub fn with_shape(
        members: usize,
        batch: usize,
        in_dim: usize,
        hidden: usize,
        out: usize,
        seed: u64,
    ) -> Self {
        let (e, b, i, h, o) = (members, batch, in_dim, hidden, out);
        let net = EnsembleNet::new(e, i, h, o, seed);
        let mut rng = Rng::new(seed ^ 0xDA7A);
        let opt = Adam::new(AdamConfig::torch_adam(1e-3), net.arena.len());
        EnsembleTrain {
            net,
            opt,
            batch: b,
            x: randn(&mut rng, e * b * i, 1.0),
            y: randn(&mut rng, e * b * o, 1.0),
            pre: (0..4).map(|_| vec![0.0; e * b * h]).collect(),
            post: (0..4).map(|_| vec![0.0; e * b * h]).collect(),
            mu: vec![0.0; e * b * o],
            raw: vec![0.0; e * b * o],
            lv: vec![0.0; e * b * o],
            dmu: vec![0.0; e * b * o],
            dlv: vec![0.0; e * b * o],
            draw: vec![0.0; e * b * o],
            dh: vec![0.0; e * b * h],
            dh2: vec![0.0; e * b * h],
            dpre: vec![0.0; e * b * h],
        }
    }
}

impl Workload for EnsembleTrain {
    fn name(&self) -> &'static str {
        "ensemble_train"
    }

    fn step(&mut self) -> f32 {
        let b = self.batch;
        let net = &mut self.net;
        let (e, o) = (net.members(), net.mean.out_dim);
        let hid = net.hidden[0].out_dim;
        net.arena.zero_grad();
        let p = &net.arena.data;
        for l in 0..4 {
            let input = if l == 0 { &self.x } else { &self.post[l - 1] };
            net.hidden[l].forward(p, input, b, &mut self.pre[l]);
            let (pre, post) = (&self.pre[l], &mut self.post[l]);
            post.par_chunks_mut(b * hid)
                .zip(pre.par_chunks(b * hid))
                .for_each(|(y, x)| Activation::Swish.forward(x, y));
        }
        net.mean.forward(p, &self.post[3], b, &mut self.mu);
        net.logvar.forward(p, &self.post[3], b, &mut self.raw);
        loss::soft_clamp(&self.raw, net.max_lv.of(p), net.min_lv.of(p), &mut self.lv);
        let mut total = 0.0;
        for k in 0..e {
            let r = k * b * o..(k + 1) * b * o;
            total += loss::ensemble_nll(
                &self.mu[r.clone()],
                &self.lv[r.clone()],
                &self.y[r.clone()],
                &mut self.dmu[r.clone()],
                &mut self.dlv[r],
            );
        }
        let (p, g) = net.arena.split();
        {
            let (gmax, gmin) = maple_nn::two_mut(g, net.max_lv, net.min_lv);
            loss::soft_clamp_backward(
                &self.raw,
                net.max_lv.of(p),
                net.min_lv.of(p),
                &self.dlv,
                &mut self.draw,
                gmax,
                gmin,
            );
            // + 0.01·Σ max_logvar − 0.01·Σ min_logvar
            gmax.iter_mut().for_each(|v| *v += 0.01);
            gmin.iter_mut().for_each(|v| *v -= 0.01);
        }
        net.mean.backward(p, g, &self.post[3], &self.dmu, b, Some(&mut self.dh));
        net.logvar.backward(p, g, &self.post[3], &self.draw, b, Some(&mut self.dh2));
        self.dh.iter_mut().zip(&self.dh2).for_each(|(a, c)| *a += c);
        for l in (0..4).rev() {
            let (pre, post, dh, dpre) = (&self.pre[l], &self.post[l], &self.dh, &mut self.dpre);
            dpre.par_chunks_mut(b * hid)
                .zip(
                    pre.par_chunks(b * hid)
                        .zip(post.par_chunks(b * hid))
                        .zip(dh.par_chunks(b * hid)),
                )
                .for_each(|(d, ((x, y), g))| Activation::Swish.backward(x, y, g, d));
            let input = if l == 0 { &self.x } else { &self.post[l - 1] };
            let dx = if l == 0 { None } else { Some(&mut self.dh[..]) };
            net.hidden[l].backward(p, g, input, &self.dpre, b, dx);
        }
        // Per-layer L2 decay on weights: ∂(wd·½‖W‖²)/∂W = wd·W.
        for (layer, &wd) in net.hidden.iter().chain([&net.mean, &net.logvar]).zip(&net.decay) {
            let w = layer.weight;
            g[w.range()].iter_mut().zip(&p[w.range()]).for_each(|(gw, &pw)| *gw += wd * pw);
        }
        let ParamArena { data, grad, .. } = &mut net.arena;
        self.opt.step(data, grad);
        total
    }
}

/// Forward-only inference of every member on the same rows, blocked: each (member, block of
/// rows) is one task that runs the whole network on cache-resident buffers.
pub struct EnsembleInfer {
    net: EnsembleNet,
    rows: usize,
    x: Vec<f32>,
    /// `[E, rows, out]` means and bounded log-variances.
    mu: Vec<f32>,
    lv: Vec<f32>,
}

/// Rows per inference task (256 rows × 200 units × 4 B = 200 KB per activation buffer).
const INFER_BLOCK: usize = 256;

impl EnsembleInfer {
    /// `members` members with `in_dim → 200×4 → out`, on `rows` rows.
    pub fn new(members: usize, in_dim: usize, out: usize, rows: usize, seed: u64) -> Self {
        let net = EnsembleNet::new(members, in_dim, 200, out, seed);
        let mut rng = Rng::new(seed ^ 0x1F);
        EnsembleInfer {
            net,
            rows,
            x: randn(&mut rng, rows * in_dim, 1.0),
            mu: vec![0.0; members * rows * out],
            lv: vec![0.0; members * rows * out],
        }
    }
}

impl Workload for EnsembleInfer {
    fn name(&self) -> &'static str {
        if self.net.members() == 20 { "ensemble20_infer" } else { "ensemble_infer" }
    }

    fn step(&mut self) -> f32 {
        let net = &self.net;
        let p = &net.arena.data;
        let (e, o, rows) = (net.members(), net.mean.out_dim, self.rows);
        let in_dim = net.hidden[0].in_dim;
        let hid = net.hidden[0].out_dim;
        let (max_lv, min_lv) = (net.max_lv.of(p), net.min_lv.of(p));
        let blocks = rows.div_ceil(INFER_BLOCK);
        let x = &self.x;
        // Output rows of member k, block j live at [k, j·BLOCK .. ]; split the outputs by member
        // then by block so every task owns its slice.
        let mu_chunks: Vec<&mut [f32]> =
            self.mu.chunks_mut(rows * o).flat_map(|m| m.chunks_mut(INFER_BLOCK * o)).collect();
        let lv_chunks: Vec<&mut [f32]> =
            self.lv.chunks_mut(rows * o).flat_map(|m| m.chunks_mut(INFER_BLOCK * o)).collect();
        mu_chunks.into_par_iter().zip(lv_chunks).enumerate().for_each_init(
            || (vec![0.0f32; INFER_BLOCK * hid], vec![0.0f32; INFER_BLOCK * hid]),
            |(a, bb), (task, (mu, lv))| {
                let (k, j) = (task / blocks, task % blocks);
                let r0 = j * INFER_BLOCK;
                let n = (rows - r0).min(INFER_BLOCK);
                let xin = &x[r0 * in_dim..(r0 + n) * in_dim];
                net.hidden[0].member(k).forward(p, xin, n, a);
                Activation::Swish.forward_inplace(&mut a[..n * hid]);
                for l in 1..4 {
                    net.hidden[l].member(k).forward(p, &a[..n * hid], n, bb);
                    Activation::Swish.forward_inplace(&mut bb[..n * hid]);
                    std::mem::swap(a, bb);
                }
                net.mean.member(k).forward(p, &a[..n * hid], n, mu);
                net.logvar.member(k).forward(p, &a[..n * hid], n, bb);
                loss::soft_clamp(&bb[..n * o], max_lv, min_lv, &mut lv[..n * o]);
            },
        );
        self.mu[0] + self.lv[e * rows * o - 1]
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

/// Every workload by name, in the order of platform.md §3, then the two extra ones.
pub const NAMES: [&str; 6] = [
    "sac_update",
    "gru_bptt",
    "ensemble_train",
    "ensemble_infer",
    "ensemble20_infer",
    "ensemble20_epoch",
];

/// Builds a workload by name.
pub fn make(name: &str, seed: u64) -> Option<Box<dyn Workload>> {
    Some(match name {
        "sac_update" => Box::new(SacUpdate::new(seed)),
        "gru_bptt" => Box::new(GruBptt::new(seed)),
        "ensemble_train" => Box::new(EnsembleTrain::new(seed)),
        "ensemble_infer" => Box::new(EnsembleInfer::new(7, 23, 18, 50_000, seed)),
        "ensemble20_infer" => Box::new(EnsembleInfer::new(20, 14, 12, 50_000, seed)),
        "ensemble20_epoch" => Box::new(Ensemble20Epoch::new(seed)),
        _ => return None,
    })
}
