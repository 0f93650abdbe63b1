//! The twin critics every memoryless agent shares (SAC with its CQL/MOBILE options, TD3+BC,
//! IQL): two ReLU Q networks on `[s, a]`, each with its Polyak target, its own Adam and its
//! forward cache, and one critic's regression step.

use maple_core::Rng;
use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, MlpCache, ParamArena, loss};

/// One critic: parameters, target, optimiser and cache.
pub(crate) struct Critic {
    /// The online parameters.
    pub(crate) arena: ParamArena,
    /// The Polyak-averaged target.
    pub(crate) target: ParamArena,
    /// Its own Adam.
    pub(crate) opt: Adam,
    /// The forward cache for a batch.
    pub(crate) cache: MlpCache,
}

/// The shared critic network (`hidden` ReLU layers then one linear output on `in_dim`
/// inputs, parameter names `q.*`) and two critics initialised by `init` from `rng` in order,
/// targets equal to them, Adam at `lr`, caches for `batch` rows.
pub(crate) fn twin_critics(
    hidden: &[usize],
    in_dim: usize,
    lr: f32,
    batch: usize,
    init: Init,
    rng: &mut Rng,
) -> (Mlp, [Critic; 2]) {
    let mut sizes = hidden.to_vec();
    sizes.push(1);
    let mut proto = ParamArena::new();
    let net = Mlp::new(&mut proto, "q", in_dim, &sizes, Activation::Relu, Activation::Identity);
    let mut critic = || {
        let mut arena = proto.clone();
        net.init(&mut arena.data, init, rng);
        Critic {
            target: arena.clone(),
            opt: Adam::new(AdamConfig::torch_adam(lr), arena.len()),
            cache: net.cache(batch),
            arena,
        }
    };
    let critics = [critic(), critic()];
    (net, critics)
}

/// One critic's regression step on `y` at `sa` (its gradient in `dq`, one Adam step).
/// Returns `(loss, mean Q)`, both before the step.
pub(crate) fn regress_critic(
    c: &mut Critic,
    net: &Mlp,
    sa: &[f32],
    y: &[f32],
    dq: &mut [f32],
) -> (f32, f32) {
    let b = y.len();
    c.arena.zero_grad();
    let q = net.forward(&c.arena.data, sa, b, &mut c.cache);
    let q_mean = q.iter().sum::<f32>() / b as f32;
    let l = loss::mse(q, y, None, dq);
    let (p, g) = c.arena.split();
    net.backward(p, g, sa, dq, &mut c.cache, None);
    let ParamArena { data, grad, .. } = &mut c.arena;
    c.opt.step(data, grad);
    (l, q_mean)
}
