//! Each layer stack actually learns a small problem, and training is bitwise deterministic for a
//! seed — also across thread counts.

use maple_core::Rng;
use maple_nn::*;

/// GRU → Linear(tanh) → Linear: predict, at every step, the input seen two steps earlier
/// (needs memory). Returns the final MSE and the trained parameters.
fn train_gru_memory_task(seed: u64, steps: usize) -> (f32, Vec<f32>) {
    let (b, t, h) = (32, 8, 16);
    let mut rng = Rng::new(seed);
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", 1, h);
    let emb = Linear::new(&mut arena, "emb", h, 8);
    let head = Linear::new(&mut arena, "head", 8, 1);
    gru.init_torch_default(&mut arena.data, &mut rng);
    emb.init(&mut arena.data, Init::TorchLinear, &mut rng);
    head.init(&mut arena.data, Init::TorchLinear, &mut rng);
    let mut opt = Adam::new(AdamConfig::torch_adam(1e-2), arena.len());
    let mut cache = gru.cache(b, t);
    let (mut y, mut z, mut e, mut out) =
        (vec![0.0; b * t * h], vec![0.0; b * t * 8], vec![0.0; b * t * 8], vec![0.0; b * t]);
    let (mut dout, mut de, mut dy) = (vec![0.0; b * t], vec![0.0; b * t * 8], vec![0.0; b * t * h]);
    let mut last = f32::INFINITY;
    let mut x = vec![0.0; b * t];
    let mut target = vec![0.0; b * t];
    for _ in 0..steps {
        for v in x.iter_mut() {
            *v = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        }
        for r in 0..b {
            for s in 0..t {
                target[r * t + s] = if s >= 2 { x[r * t + s - 2] } else { 0.0 };
            }
        }
        arena.zero_grad();
        let p = &arena.data;
        gru.forward(p, &x, None, None, b, t, &mut y, &mut cache);
        emb.forward(p, &y, b * t, &mut z);
        Activation::Tanh.forward(&z, &mut e);
        head.forward(p, &e, b * t, &mut out);
        last = loss::mse(&out, &target, None, &mut dout);
        let (p, g) = arena.split();
        head.backward(p, g, &e, &dout, b * t, Some(&mut de));
        Activation::Tanh.backward_inplace(&e, &mut de);
        emb.backward(p, g, &y, &de, b * t, Some(&mut dy));
        gru.backward(p, g, &x, &dy, None, &mut cache, None, None);
        let ParamArena { data, grad, .. } = &mut arena;
        clip_grad_norm(grad, 10.0);
        opt.step(data, grad);
    }
    (last, arena.data)
}

#[test]
fn gru_learns_a_two_step_memory_task() {
    let (mse, _) = train_gru_memory_task(0, 600);
    // Predicting zero everywhere scores 0.75 (targets are ±1 on 6 of 8 steps).
    assert!(mse < 0.05, "GRU did not learn the memory task: mse {mse}");
}

#[test]
fn training_is_bitwise_deterministic_for_a_seed() {
    let (_, a) = train_gru_memory_task(3, 20);
    let (_, b) = train_gru_memory_task(3, 20);
    let (_, c) = train_gru_memory_task(4, 20);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&c).any(|(x, y)| x != y));
}

#[test]
fn mlp_with_tanh_gaussian_head_learns_to_hit_a_target_action() {
    // Maximise −‖tanh(u) − a*‖² + 0.01·(−log π): the mean should move to atanh(a*).
    let mut rng = Rng::new(2);
    let (b, d) = (64, 2);
    let target = [0.5f32, -0.7];
    let mut arena = ParamArena::new();
    let net = Mlp::new(&mut arena, "pi", 3, &[32, 2 * d], Activation::Relu, Activation::Identity);
    net.init(&mut arena.data, Init::TorchLinear, &mut rng);
    let head =
        TanhGaussian(GaussianHeadConfig { log_std_min: -5.0, log_std_max: 2.0, mean_clip: None });
    let mut cache = net.cache(b);
    let mut hc = GaussianCache::new(b, d);
    let mut opt = Adam::new(AdamConfig::torch_adam(3e-3), arena.len());
    let obs: Vec<f32> = (0..b * 3).map(|_| rng.normal()).collect();
    let (mut mean, mut ls, mut eps) = (vec![0.0; b * d], vec![0.0; b * d], vec![0.0; b * d]);
    let (mut a, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
    let (mut dm, mut dl, mut dout) = (vec![0.0; b * d], vec![0.0; b * d], vec![0.0; b * 2 * d]);
    for _ in 0..1500 {
        arena.zero_grad();
        let out = net.forward(&arena.data, &obs, b, &mut cache).to_vec();
        for r in 0..b {
            mean[r * d..(r + 1) * d].copy_from_slice(&out[r * 2 * d..r * 2 * d + d]);
            ls[r * d..(r + 1) * d].copy_from_slice(&out[r * 2 * d + d..(r + 1) * 2 * d]);
        }
        rng.fill_normal(&mut eps);
        head.sample(&mean, &ls, &eps, b, &mut a, &mut lp, &mut hc);
        let da: Vec<f32> =
            a.iter().enumerate().map(|(k, &v)| 2.0 * (v - target[k % d]) / b as f32).collect();
        let dlp = vec![0.01 / b as f32; b];
        head.backward(Some(&da), Some(&dlp), &hc, &mut dm, &mut dl);
        for r in 0..b {
            dout[r * 2 * d..r * 2 * d + d].copy_from_slice(&dm[r * d..(r + 1) * d]);
            dout[r * 2 * d + d..(r + 1) * 2 * d].copy_from_slice(&dl[r * d..(r + 1) * d]);
        }
        let (p, g) = arena.split();
        net.backward(p, g, &obs, &dout, &mut cache, None);
        let ParamArena { data, grad, .. } = &mut arena;
        opt.step(data, grad);
    }
    let mut det = vec![0.0; b * d];
    head.deterministic(&mean, &mut det);
    for r in 0..b {
        for j in 0..d {
            assert!(
                (det[r * d + j] - target[j]).abs() < 0.05,
                "row {r}: {:?}",
                &det[r * d..(r + 1) * d]
            );
        }
    }
}
