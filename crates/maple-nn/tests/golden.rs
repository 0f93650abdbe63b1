//! The engine against golden values computed by PyTorch in float64
//! (`tests/golden/make_golden.py` generates `tests/golden/golden.json`).

use maple_nn::*;
use serde_json::Value;

fn golden() -> Value {
    serde_json::from_str(include_str!("golden/golden.json")).expect("golden.json parses")
}

fn v(x: &Value, key: &str) -> Vec<f32> {
    x[key]
        .as_array()
        .unwrap_or_else(|| panic!("missing {key}"))
        .iter()
        .map(|f| f.as_f64().unwrap() as f32)
        .collect()
}

fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{what}[{i}]: {x} vs PyTorch {y}");
    }
}

#[test]
fn gru_forward_and_bptt_match_pytorch() {
    let g = &golden()["gru"];
    let n = |k: &str| g[k].as_u64().unwrap() as usize;
    let (b, t, i, h) = (n("B"), n("T"), n("I"), n("H"));
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", i, h);
    arena.view_mut(gru.w_ih).copy_from_slice(&v(g, "weight_ih"));
    arena.view_mut(gru.w_hh).copy_from_slice(&v(g, "weight_hh"));
    arena.view_mut(gru.b_ih).copy_from_slice(&v(g, "bias_ih"));
    arena.view_mut(gru.b_hh).copy_from_slice(&v(g, "bias_hh"));
    let (x, h0, wy, wh) = (v(g, "x"), v(g, "h0"), v(g, "wy"), v(g, "wh"));
    let mut cache = gru.cache(b, t);
    let mut y = vec![0.0; b * t * h];
    gru.forward(&arena.data, &x, Some(&h0), None, b, t, &mut y, &mut cache);
    close("y", &y, &v(g, "y"), 1e-6);
    let (mut dx, mut dh0) = (vec![0.0; b * t * i], vec![0.0; b * h]);
    let (p, gr) = arena.split();
    gru.backward(p, gr, &x, &wy, Some(&wh), &mut cache, Some(&mut dx), Some(&mut dh0));
    close("grad_weight_ih", arena.grad_of(gru.w_ih), &v(g, "grad_weight_ih"), 1e-5);
    close("grad_weight_hh", arena.grad_of(gru.w_hh), &v(g, "grad_weight_hh"), 1e-5);
    close("grad_bias_ih", arena.grad_of(gru.b_ih), &v(g, "grad_bias_ih"), 1e-5);
    close("grad_bias_hh", arena.grad_of(gru.b_hh), &v(g, "grad_bias_hh"), 1e-5);
    close("grad_x", &dx, &v(g, "grad_x"), 1e-5);
    close("grad_h0", &dh0, &v(g, "grad_h0"), 1e-5);
}

fn adam_run(cfg: AdamConfig) -> Vec<f32> {
    let mut p = vec![1.0f32, -2.0, 0.5, 3.0];
    let target = [0.0f32, 1.0, -1.0, 2.0];
    let w = [1.0f32, 0.5, 2.0, 0.1];
    let mut opt = Adam::new(cfg, 4);
    for _ in 0..5 {
        let g: Vec<f32> = (0..4).map(|i| 2.0 * w[i] * (p[i] - target[i])).collect();
        opt.step(&mut p, &g);
    }
    p
}

#[test]
fn adam_adam_l2_and_adamw_match_pytorch() {
    let g = golden();
    let to = |k: &str| {
        g[k].as_array().unwrap().iter().map(|f| f.as_f64().unwrap() as f32).collect::<Vec<_>>()
    };
    close("adam", &adam_run(AdamConfig::torch_adam(0.01)), &to("adam"), 1e-6);
    let mut l2 = AdamConfig::torch_adam(0.01);
    l2.weight_decay = 0.1;
    close("adam_l2", &adam_run(l2), &to("adam_l2"), 1e-6);
    close("adamw", &adam_run(AdamConfig::torch_adamw(0.01, 0.1)), &to("adamw"), 1e-6);
}

#[test]
fn tanh_gaussian_matches_pytorch_distributions() {
    let g = &golden()["tanh_gaussian"];
    let head =
        TanhGaussian(GaussianHeadConfig { log_std_min: -20.0, log_std_max: 2.0, mean_clip: None });
    let mut c = GaussianCache::new(2, 2);
    let (mut a, mut lp) = (vec![0.0; 4], vec![0.0; 2]);
    head.sample(&v(g, "mu"), &v(g, "log_std"), &v(g, "eps"), 2, &mut a, &mut lp, &mut c);
    close("action", &a, &v(g, "action"), 1e-6);
    close("logp", &lp, &v(g, "logp"), 1e-5);
}
