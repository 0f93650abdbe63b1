use super::*;

#[test]
fn adam_first_step_is_lr_times_sign() {
    // After one step m̂ = g, v̂ = g², so Δ = −lr·g/(|g| + ε) ≈ −lr·sign(g).
    let mut p = vec![1.0f32, -2.0, 0.5];
    let g = vec![0.3f32, -4.0, 1e-3];
    let mut opt = Adam::new(AdamConfig::torch_adam(0.1), 3);
    opt.step(&mut p, &g);
    assert!((p[0] - 0.9).abs() < 1e-6);
    assert!((p[1] + 1.9).abs() < 1e-6);
    assert!((p[2] - (0.5 - 0.1 * 1e-3 / (1e-3 + 1e-8))).abs() < 1e-6);
}

#[test]
fn adam_matches_hand_computed_second_step() {
    let (b1, b2, lr, eps) = (0.9f64, 0.999f64, 0.01f64, 1e-8f64);
    let mut p = vec![0.0f32];
    let mut opt = Adam::new(AdamConfig::torch_adam(lr as f32), 1);
    opt.step(&mut p, &[1.0]);
    opt.step(&mut p, &[-0.5]);
    let m1 = (1.0 - b1) * 1.0;
    let v1 = (1.0 - b2) * 1.0;
    let p1 = -lr * (m1 / (1.0 - b1)) / ((v1 / (1.0 - b2)).sqrt() + eps);
    let m2 = b1 * m1 + (1.0 - b1) * -0.5;
    let v2 = b2 * v1 + (1.0 - b2) * 0.25;
    let p2 = p1 - lr * (m2 / (1.0 - b1 * b1)) / ((v2 / (1.0 - b2 * b2)).sqrt() + eps);
    assert!((p[0] as f64 - p2).abs() < 1e-6, "{} vs {p2}", p[0]);
}

#[test]
fn adamw_decays_and_l2_adds_to_gradient() {
    let mut p = vec![2.0f32];
    let mut w = Adam::new(AdamConfig::torch_adamw(0.1, 0.5), 1);
    w.step(&mut p, &[0.0]);
    // Zero gradient: only the decoupled decay acts (m = 0 so the Adam term is 0).
    assert!((p[0] - 2.0 * (1.0 - 0.05)).abs() < 1e-6);
    let mut q = vec![2.0f32];
    let mut cfg = AdamConfig::torch_adam(0.1);
    cfg.weight_decay = 0.5;
    let mut a = Adam::new(cfg, 1);
    a.step(&mut q, &[0.0]);
    // L2: g = 1.0, first step moves by lr.
    assert!((q[0] - 1.9).abs() < 1e-6);
}

#[test]
fn parallel_and_serial_updates_are_bitwise_equal() {
    let n = 300_000;
    let mut rng = maple_core::Rng::new(4);
    let p0: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
    let g: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
    let cfg = AdamConfig::torch_adamw(1e-3, 0.01);
    // Outside rayon: the chunked parallel path (with more than one thread in the pool).
    let mut a = p0.clone();
    let mut oa = Adam::new(cfg, n);
    oa.step(&mut a, &g);
    oa.step(&mut a, &g);
    // Inside a rayon task: the serial path.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let b = pool.install(|| {
        let mut b = p0.clone();
        let mut ob = Adam::new(cfg, n);
        ob.step(&mut b, &g);
        ob.step(&mut b, &g);
        b
    });
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn exported_state_resumes_bitwise() {
    let n = 37;
    let mut rng = maple_core::Rng::new(8);
    let p0: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
    let grads: Vec<Vec<f32>> = (0..12).map(|_| (0..n).map(|_| rng.normal()).collect()).collect();
    for cfg in [AdamConfig::torch_adam(1e-2), AdamConfig::torch_adamw(3e-3, 0.1)] {
        let (k, m) = (5, 7);
        // Straight: k + m steps.
        let mut straight = p0.clone();
        let mut a = Adam::new(cfg, n);
        for g in &grads[..k + m] {
            a.step(&mut straight, g);
        }
        // k steps, export, a fresh optimiser (other hyper-parameters) imports, m steps.
        let mut resumed = p0.clone();
        let mut b = Adam::new(cfg, n);
        for g in &grads[..k] {
            b.step(&mut resumed, g);
        }
        let st = b.state();
        assert_eq!(st.t, k as u64);
        assert!(st.v.iter().all(|&v| v > 0.0));
        let mut c = Adam::new(AdamConfig::torch_adam(0.5), n);
        c.set_state(st).unwrap();
        assert_eq!(c.cfg, cfg);
        for g in &grads[k..k + m] {
            c.step(&mut resumed, g);
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&straight), bits(&resumed));
        assert_eq!(bits(&a.m), bits(&c.m));
        assert_eq!(bits(&a.v), bits(&c.v));
        assert_eq!(a.t, c.t);
        // Without the moments the continuation differs (the test can fail).
        let mut naive = p0.clone();
        let mut d = Adam::new(cfg, n);
        for g in &grads[..k] {
            d.step(&mut naive, g);
        }
        let mut e = Adam::new(cfg, n);
        for g in &grads[k..k + m] {
            e.step(&mut naive, g);
        }
        assert_ne!(bits(&straight), bits(&naive));
    }
}

#[test]
fn set_state_refuses_a_length_mismatch_and_keeps_the_old_state() {
    let mut a = Adam::new(AdamConfig::torch_adam(1e-3), 4);
    let mut p = vec![1.0f32; 4];
    a.step(&mut p, &[0.1, 0.2, 0.3, 0.4]);
    let before = a.state();
    let mut wrong = Adam::new(AdamConfig::torch_adam(1e-3), 5).state();
    let err = a.set_state(wrong.clone()).unwrap_err().to_string();
    assert!(err.contains("first moments hold 5 values") && err.contains("4 parameters"), "{err}");
    wrong.m.truncate(4);
    let err = a.set_state(wrong).unwrap_err().to_string();
    assert!(err.contains("second moments hold 5 values"), "{err}");
    assert_eq!(a.state(), before);
}

#[test]
fn clipping_and_polyak() {
    let mut g = vec![3.0f32, 4.0];
    let n = clip_grad_norm(&mut g, 1.0);
    assert!((n - 5.0).abs() < 1e-6);
    assert!((grad_norm(&g) - 1.0).abs() < 1e-5);
    let mut t = vec![0.0f32, 1.0];
    polyak(&mut t, &[1.0, 1.0], 0.005);
    assert_eq!(t, vec![0.005, 1.0]);
}
