//! Every backward pass of the engine against central finite differences, on small shapes.
//!
//! Each check builds a scalar loss `L = Σ w ⊙ output` with fixed random weights `w`, gets the
//! analytic gradient by calling the layer's backward with `dy = w`, and compares it with
//! `(L(x+h) − L(x−h)) / 2h` evaluated through the forward pass (losses accumulated in f64).

use maple_core::Rng;
use maple_nn::*;

const H: f32 = 3e-2;
/// A smaller step where a relu kink could be crossed.
const H_KINK: f32 = 2e-3;
/// Per coordinate: |analytic − numeric| ≤ ATOL + RTOL·max(|analytic|, |numeric|). ATOL is the
/// f32 rounding floor of the forward passes: a loss of ~100 summed f32 terms carries rounding
/// noise ~1e-6, divided by the step 2h. Measured worst errors are 1e-5 … 1.2e-4 at H and up to
/// 3e-4 at H_KINK; a wrong term in a backward pass shows up as errors of order 1e-2 … 1.
const RTOL: f64 = 2e-3;
const ATOL: f64 = 2e-4;
/// The rounding floor at the small step used where a relu kink could be crossed.
const ATOL_KINK: f64 = 6e-4;

fn randn(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.normal() * scale).collect()
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
}

fn assert_check(what: &str, c: GradCheck) {
    assert_check_tol(what, c, ATOL)
}

fn assert_check_tol(what: &str, c: GradCheck, atol: f64) {
    eprintln!(
        "{what}: max abs {:.2e}, max rel {:.2e} over {}",
        c.max_abs_err, c.max_rel_err, c.checked
    );
    assert!(c.checked > 0);
    assert!(c.passes(atol, RTOL), "{what}: gradient check failed: {c:?}");
}

#[test]
fn linear_backward_matches_finite_differences() {
    let mut rng = Rng::new(1);
    let (b, i, o) = (4, 5, 3);
    let mut arena = ParamArena::new();
    let l = Linear::new(&mut arena, "l", i, o);
    l.init(&mut arena.data, Init::TorchLinear, &mut rng);
    let mut x = randn(&mut rng, b * i, 1.0);
    let w = randn(&mut rng, b * o, 1.0);
    let mut y = vec![0.0; b * o];
    let mut dx = vec![0.0; b * i];
    let (p, g) = arena.split();
    l.backward(p, g, &x, &w, b, Some(&mut dx));
    let analytic = arena.grad.clone();
    let xs = x.clone();
    let mut data = arena.data.clone();
    let c = check_gradient(
        &mut data,
        &analytic,
        |d| {
            l.forward(d, &xs, b, &mut y);
            dot(&y, &w)
        },
        H,
        None,
        1e-2,
    );
    assert_check("linear params", c);
    let d = arena.data.clone();
    let c = check_gradient(
        &mut x,
        &dx,
        |x| {
            l.forward(&d, x, b, &mut y);
            dot(&y, &w)
        },
        H,
        None,
        1e-2,
    );
    assert_check("linear input", c);
}

#[test]
fn mlp_backward_matches_finite_differences_for_every_activation() {
    for (k, act) in [
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Swish,
        Activation::Relu,
        Activation::Identity,
    ]
    .into_iter()
    .enumerate()
    {
        let mut rng = Rng::new(10 + k as u64);
        let (b, i) = (3, 4);
        let mut arena = ParamArena::new();
        let net = Mlp::new(&mut arena, "m", i, &[6, 5, 2], act, Activation::Tanh);
        net.init(&mut arena.data, Init::TorchLinear, &mut rng);
        let mut x = randn(&mut rng, b * i, 1.0);
        let w = randn(&mut rng, b * 2, 1.0);
        let mut cache = net.cache(b);
        let mut dx = vec![0.0; b * i];
        net.forward(&arena.data, &x, b, &mut cache);
        let (p, g) = arena.split();
        net.backward(p, g, &x, &w, &mut cache, Some(&mut dx));
        let analytic = arena.grad.clone();
        // The input-only backward gives the same input gradient.
        let mut dx_only = vec![0.0; b * i];
        net.forward(&arena.data, &x, b, &mut cache);
        net.backward_input_only(&arena.data, &w, &mut cache, &mut dx_only);
        assert_eq!(dx_only, dx);
        let xs = x.clone();
        let mut data = arena.data.clone();
        let mut c2 = net.cache(b);
        let h = if act == Activation::Relu { H_KINK } else { H };
        let c = check_gradient(
            &mut data,
            &analytic,
            |d| dot(net.forward(d, &xs, b, &mut c2), &w),
            h,
            None,
            1e-2,
        );
        let atol = if act == Activation::Relu { ATOL_KINK } else { ATOL };
        assert_check_tol(&format!("mlp {act:?} params"), c, atol);
        let d = arena.data.clone();
        let c =
            check_gradient(&mut x, &dx, |x| dot(net.forward(&d, x, b, &mut c2), &w), h, None, 1e-2);
        assert_check_tol(&format!("mlp {act:?} input"), c, atol);
    }
}

#[test]
fn gru_bptt_matches_finite_differences_with_mask_h0_and_final_state() {
    let mut rng = Rng::new(3);
    let (b, t, i, h) = (3, 4, 5, 6);
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", i, h);
    gru.init(&mut arena.data, Init::Uniform { bound: 0.6 }, &mut rng);
    let mut x = randn(&mut rng, b * t * i, 1.0);
    let mut h0 = randn(&mut rng, b * h, 0.5);
    // Row 1 has length 2, row 2 has a hole (valid, invalid, valid, valid).
    let mask = vec![1., 1., 1., 1., 1., 1., 0., 0., 1., 0., 1., 1.];
    let wy = randn(&mut rng, b * t * h, 1.0);
    let wh = randn(&mut rng, b * h, 1.0);
    let mut cache = gru.cache(b, t);
    let mut y = vec![0.0; b * t * h];
    gru.forward(&arena.data, &x, Some(&h0), Some(&mask), b, t, &mut y, &mut cache);
    let mut dx = vec![0.0; b * t * i];
    let mut dh0 = vec![0.0; b * h];
    let (p, g) = arena.split();
    gru.backward(p, g, &x, &wy, Some(&wh), &mut cache, Some(&mut dx), Some(&mut dh0));
    let analytic = arena.grad.clone();
    let mut c2 = gru.cache(b, t);
    let mut loss = |d: &[f32], x: &[f32], h0: &[f32]| {
        let mut y = vec![0.0; b * t * h];
        gru.forward(d, x, Some(h0), Some(&mask), b, t, &mut y, &mut c2);
        dot(&y, &wy) + dot(c2.final_hidden(), &wh)
    };
    let mut data = arena.data.clone();
    let (xs, h0s) = (x.clone(), h0.clone());
    let c = check_gradient(&mut data, &analytic, |d| loss(d, &xs, &h0s), H, None, 1e-2);
    assert_check("gru params", c);
    let d = arena.data.clone();
    let c = check_gradient(&mut x, &dx, |x| loss(&d, x, &h0s), H, None, 1e-2);
    assert_check("gru input", c);
    let xs = x.clone();
    let c = check_gradient(&mut h0, &dh0, |h0| loss(&d, &xs, h0), H, None, 1e-2);
    assert_check("gru h0", c);
    // Masked steps carry the state: row 1's outputs at steps 2 and 3 equal its step-1 output.
    assert_eq!(&y[(4 + 1) * h..(4 + 2) * h], &y[(4 + 2) * h..(4 + 3) * h]);
}

#[test]
fn gru_backward_of_a_large_batch_matches_its_rows_alone() {
    // 130 rows × 128 units: the gate loop splits its rows in two parallel halves (65 + 65);
    // every row's input and initial-state gradients must equal those of the row run alone, and
    // the parameter gradients their sum.
    let mut rng = Rng::new(11);
    let (b, t, i, h) = (130, 3, 5, 128);
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "gru", i, h);
    gru.init(&mut arena.data, Init::Uniform { bound: 0.3 }, &mut rng);
    let x = randn(&mut rng, b * t * i, 1.0);
    let h0 = randn(&mut rng, b * h, 0.5);
    let mask: Vec<f32> = (0..b * t).map(|k| if k % 7 == 3 { 0.0 } else { 1.0 }).collect();
    let wy = randn(&mut rng, b * t * h, 1.0);
    let wh = randn(&mut rng, b * h, 1.0);
    let run = |arena: &mut ParamArena, rows: std::ops::Range<usize>| {
        let n = rows.len();
        let (xs, h0s) =
            (&x[rows.start * t * i..rows.end * t * i], &h0[rows.start * h..rows.end * h]);
        let (ms, wys) =
            (&mask[rows.start * t..rows.end * t], &wy[rows.start * t * h..rows.end * t * h]);
        let mut cache = gru.cache(n, t);
        let mut y = vec![0.0; n * t * h];
        gru.forward(&arena.data, xs, Some(h0s), Some(ms), n, t, &mut y, &mut cache);
        let (mut dx, mut dh0) = (vec![0.0; n * t * i], vec![0.0; n * h]);
        let (p, g) = arena.split();
        let whs = &wh[rows.start * h..rows.end * h];
        gru.backward(p, g, xs, wys, Some(whs), &mut cache, Some(&mut dx), Some(&mut dh0));
        (dx, dh0)
    };
    let (dx, dh0) = run(&mut arena, 0..b);
    let all = arena.grad.clone();
    arena.grad.fill(0.0);
    let near = |a: &[f32], b: &[f32], tol: f32| a.iter().zip(b).all(|(u, v)| (u - v).abs() <= tol);
    for r in 0..b {
        let (dxr, dh0r) = run(&mut arena, r..r + 1);
        assert!(near(&dxr, &dx[r * t * i..(r + 1) * t * i], 1e-5), "dx of row {r}");
        assert!(near(&dh0r, &dh0[r * h..(r + 1) * h], 1e-5), "dh0 of row {r}");
    }
    let scale = all.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 1.0 && near(&arena.grad, &all, 1e-4 * scale), "parameter gradients");
}

#[test]
fn gru_two_steps_hand_computed() {
    // H = 1, in = 1. Gate order r, z, n. Expected values written out by hand:
    // step 1 (x = 1, h0 = 0.5): r = σ(0.5+0.1+0.2·0.5) = σ(0.7) = 0.668188,
    //   z = σ(−0.3+0+0.4·0.5+0.1) = σ(0) = 0.5, n = tanh(0.8−0.1+r·(−0.6·0.5+0.05)) = 0.487635,
    //   h1 = (1−z)·n + z·h0 = 0.493818.
    // step 2 (x = −2): r = 0.309761, z = 0.710441, n = −0.944295, h2 = 0.077399.
    let mut arena = ParamArena::new();
    let gru = Gru::new(&mut arena, "g", 1, 1);
    arena.view_mut(gru.w_ih).copy_from_slice(&[0.5, -0.3, 0.8]);
    arena.view_mut(gru.w_hh).copy_from_slice(&[0.2, 0.4, -0.6]);
    arena.view_mut(gru.b_ih).copy_from_slice(&[0.1, 0.0, -0.1]);
    arena.view_mut(gru.b_hh).copy_from_slice(&[0.0, 0.1, 0.05]);
    let mut cache = gru.cache(1, 2);
    let mut y = vec![0.0; 2];
    gru.forward(&arena.data, &[1.0, -2.0], Some(&[0.5]), None, 1, 2, &mut y, &mut cache);
    assert!((y[0] - 0.493_817_6).abs() < 1e-6, "{}", y[0]);
    assert!((y[1] - 0.077_399_2).abs() < 1e-6, "{}", y[1]);
    // One step at a time from the explicit hidden state gives the same numbers.
    let mut h1 = [0.0];
    gru.step(&arena.data, &[1.0], &[0.5], 1, &mut h1, &mut cache);
    let mut h2 = [0.0];
    gru.step(&arena.data, &[-2.0], &h1, 1, &mut h2, &mut cache);
    assert_eq!([h1[0], h2[0]], [y[0], y[1]]);
}

fn head_cfg() -> GaussianHeadConfig {
    GaussianHeadConfig { log_std_min: -5.0, log_std_max: 2.0, mean_clip: Some(9.0) }
}

#[test]
fn tanh_gaussian_backward_matches_finite_differences() {
    let mut rng = Rng::new(4);
    let (b, d) = (4, 3);
    let head = TanhGaussian(head_cfg());
    let mut mean = randn(&mut rng, b * d, 1.0);
    let mut log_std = randn(&mut rng, b * d, 0.5);
    log_std[0] = 3.0; // clipped: zero gradient
    mean[1] = -10.0; // clipped: zero gradient
    let eps = randn(&mut rng, b * d, 1.0);
    let wa = randn(&mut rng, b * d, 1.0);
    let wl = randn(&mut rng, b, 1.0);
    let mut c = GaussianCache::new(b, d);
    let (mut a, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
    head.sample(&mean, &log_std, &eps, b, &mut a, &mut lp, &mut c);
    let (mut dm, mut dl) = (vec![0.0; b * d], vec![0.0; b * d]);
    head.backward(Some(&wa), Some(&wl), &c, &mut dm, &mut dl);
    assert_eq!(dl[0], 0.0);
    assert_eq!(dm[1], 0.0);
    let mut c2 = GaussianCache::new(b, d);
    let ls = log_std.clone();
    let cm = check_gradient(
        &mut mean,
        &dm,
        |m| {
            let (mut a, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
            head.sample(m, &ls, &eps, b, &mut a, &mut lp, &mut c2);
            dot(&a, &wa) + dot(&lp, &wl)
        },
        H,
        None,
        1e-2,
    );
    assert_check("tanh-gaussian mean", cm);
    let ms = mean.clone();
    let cl = check_gradient(
        &mut log_std,
        &dl,
        |l| {
            let (mut a, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
            head.sample(&ms, l, &eps, b, &mut a, &mut lp, &mut c2);
            dot(&a, &wa) + dot(&lp, &wl)
        },
        H,
        None,
        1e-2,
    );
    assert_check("tanh-gaussian log_std", cl);
}

#[test]
fn tanh_gaussian_log_prob_matches_closed_form() {
    // log π(a) = Σ_j log N(u_j; μ_j, σ_j) − log(1 − tanh²(u_j)), computed here in f64 directly.
    let head =
        TanhGaussian(GaussianHeadConfig { log_std_min: -20.0, log_std_max: 2.0, mean_clip: None });
    let mean = [0.3f32, -1.2, 4.0];
    let log_std = [-0.5f32, 0.2, -1.0];
    let eps = [0.7f32, -1.5, 2.0];
    let mut c = GaussianCache::new(1, 3);
    let (mut a, mut lp) = ([0.0f32; 3], [0.0f32; 1]);
    head.sample(&mean, &log_std, &eps, 1, &mut a, &mut lp, &mut c);
    let mut expected = 0.0f64;
    for j in 0..3 {
        let (mu, ls, e) = (mean[j] as f64, log_std[j] as f64, eps[j] as f64);
        let s = ls.exp();
        let u = mu + s * e;
        let gauss = -0.5 * ((u - mu) / s).powi(2) - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
        expected += gauss - (1.0 - u.tanh().powi(2)).ln();
        assert!((a[j] as f64 - u.tanh()).abs() < 1e-6);
    }
    assert!((lp[0] as f64 - expected).abs() < 1e-4, "{} vs {expected}", lp[0]);
    // log_prob of the produced action reproduces the sample's log-density.
    let mut lp2 = [0.0f32];
    head.log_prob(&mean, &log_std, &a, 1, 3, &mut lp2);
    assert!((lp2[0] - lp[0]).abs() < 2e-3, "{} vs {}", lp2[0], lp[0]);
    let mut det = [0.0f32; 3];
    head.deterministic(&mean, &mut det);
    assert!((det[2] - 4.0f32.tanh()).abs() < 1e-7);
}

#[test]
fn diag_gaussian_backward_and_entropy() {
    let mut rng = Rng::new(5);
    let (b, d) = (3, 2);
    let head = DiagGaussian(head_cfg());
    let mut mean = randn(&mut rng, b * d, 1.0);
    let mut log_std = randn(&mut rng, b * d, 0.5);
    let eps = randn(&mut rng, b * d, 1.0);
    let wu = randn(&mut rng, b * d, 1.0);
    let wl = randn(&mut rng, b, 1.0);
    let mut c = GaussianCache::new(b, d);
    let (mut u, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
    head.sample(&mean, &log_std, &eps, b, &mut u, &mut lp, &mut c);
    let (mut dm, mut dl) = (vec![0.0; b * d], vec![0.0; b * d]);
    head.backward(Some(&wu), Some(&wl), &c, &mut dm, &mut dl);
    let mut c2 = GaussianCache::new(b, d);
    let ls = log_std.clone();
    let cm = check_gradient(
        &mut mean,
        &dm,
        |m| {
            let (mut u, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
            head.sample(m, &ls, &eps, b, &mut u, &mut lp, &mut c2);
            dot(&u, &wu) + dot(&lp, &wl)
        },
        H,
        None,
        1e-2,
    );
    assert_check("gaussian mean", cm);
    let ms = mean.clone();
    let cl = check_gradient(
        &mut log_std,
        &dl,
        |l| {
            let (mut u, mut lp) = (vec![0.0; b * d], vec![0.0; b]);
            head.sample(&ms, l, &eps, b, &mut u, &mut lp, &mut c2);
            dot(&u, &wu) + dot(&lp, &wl)
        },
        H,
        None,
        1e-2,
    );
    assert_check("gaussian log_std", cl);
    // Entropy of N(0, σ²) per dimension is ½ ln(2πe σ²).
    let mut ent = [0.0f32];
    head.entropy(&[0.5, -1.0], 1, 2, &mut ent);
    let expected: f64 = [0.5f64, -1.0]
        .iter()
        .map(|ls| 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + ls)
        .sum();
    assert!((ent[0] as f64 - expected).abs() < 1e-5);
}

#[test]
fn categorical_backward_matches_finite_differences() {
    let mut rng = Rng::new(6);
    let (b, k) = (4, 3);
    let mut logits = randn(&mut rng, b * k, 1.5);
    let actions = [0usize, 2, 1, 2];
    let wl = randn(&mut rng, b, 1.0);
    let we = randn(&mut rng, b, 1.0);
    let mut cat = Categorical::new(b, k);
    cat.forward(&logits, b);
    let mut dlog = vec![0.0; b * k];
    cat.backward(&actions, &wl, Some(&we), &mut dlog);
    let mut c2 = Categorical::new(b, k);
    let c = check_gradient(
        &mut logits,
        &dlog,
        |l| {
            c2.forward(l, b);
            (0..b)
                .map(|i| {
                    wl[i] as f64 * c2.log_prob(i, actions[i]) as f64
                        + we[i] as f64 * c2.entropy(i) as f64
                })
                .sum()
        },
        H,
        None,
        1e-2,
    );
    assert_check("categorical", c);
    // Known values: uniform logits give log p = −ln 3, entropy ln 3.
    let mut u = Categorical::new(1, 3);
    u.forward(&[2.0, 2.0, 2.0], 1);
    assert!((u.log_prob(0, 1) + 3f32.ln()).abs() < 1e-6);
    assert!((u.entropy(0) - 3f32.ln()).abs() < 1e-6);
    // Sampling follows the probabilities.
    u.forward(&[0.0, (3f32).ln(), f32::NEG_INFINITY], 1);
    let mut r = Rng::new(0);
    let n = 20_000;
    let ones = (0..n).filter(|_| u.sample(0, &mut r) == 1).count();
    assert!(((ones as f64 / n as f64) - 0.75).abs() < 0.01);
    assert_eq!(u.argmax(0), 1);
}

#[test]
fn masked_mse_is_the_mean_over_valid_elements() {
    // MSE with a mask: only valid elements count.
    let mut g = [0.0f32; 3];
    let m = loss::mse(&[1.0, 2.0, 5.0], &[0.0, 0.0, 0.0], Some(&[1.0, 1.0, 0.0]), &mut g);
    assert!((m - 2.5).abs() < 1e-6);
    assert_eq!(g, [1.0, 2.0, 0.0]);
    // An empty mask: zero loss and zero gradient.
    let m = loss::mse(&[1.0], &[0.0], Some(&[0.0]), &mut g[..1]);
    assert_eq!((m, g[0]), (0.0, 0.0));
}

#[test]
fn activations_backward_match_finite_differences() {
    let mut rng = Rng::new(8);
    for act in [
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Swish,
        Activation::Relu,
        Activation::Identity,
    ] {
        let mut x = randn(&mut rng, 20, 2.0);
        // Keep relu's inputs away from its kink.
        x.iter_mut().for_each(|v| {
            if v.abs() < 0.05 {
                *v += 0.1
            }
        });
        let w = randn(&mut rng, 20, 1.0);
        let mut y = vec![0.0; 20];
        act.forward(&x, &mut y);
        let mut dx = vec![0.0; 20];
        act.backward(&x, &y, &w, &mut dx);
        let c = check_gradient(
            &mut x,
            &dx,
            |x| {
                let mut y = vec![0.0; 20];
                act.forward(x, &mut y);
                dot(&y, &w)
            },
            if act == Activation::Relu { H_KINK } else { H },
            None,
            1e-2,
        );
        assert_check(&format!("{act:?}"), c);
    }
}
