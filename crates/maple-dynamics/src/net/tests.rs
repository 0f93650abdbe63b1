use super::*;
use maple_nn::check_gradient;

#[test]
fn transposed_inference_matches_the_plain_path() {
    // The paper's sizes (4 × 200) on Hopper (in 14, out 12) and Walker2d / HalfCheetah
    // (in 23, out 18), and a narrower net; every row count 1..=300 through the per-member
    // path (the rollout's members see any count: blocks of 1–7 rows take gemm's small-row
    // kernel, whose rounding differs from the [out, in] path's), and 300 rows through the
    // all-member path with a member subset.
    let bits = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let close = |a: &[f32], b: &[f32]| {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5 * (1.0 + x.abs().max(y.abs())))
    };
    for (i, o, h, l) in [(14, 12, 200, 4), (23, 18, 200, 4), (5, 3, 7, 2)] {
        let mut net = Net::zeros(Layout::new(i, o, h, l), 3, 0.5, -10.0);
        net.init(Init::TorchLinear, &Rng::new(4));
        let mut rng = Rng::new(5);
        let t = net.transposed();
        for n in 1..=300 {
            let x: Vec<f32> = (0..n * i).map(|_| rng.normal()).collect();
            let (mut m1, mut v1) = (vec![0.0; n * o], vec![0.0; n * o]);
            let (mut m2, mut v2) = (m1.clone(), v1.clone());
            net.infer_member(1, &x, n, &mut m1, &mut v1, None);
            net.infer_member(1, &x, n, &mut m2, &mut v2, Some(&t));
            assert!(close(&m1, &m2) && close(&v1, &v2), "{n} rows");
            // The same rows again give the same bits (nothing depends on state or threads).
            let (mut m3, mut v3) = (vec![0.0; n * o], vec![0.0; n * o]);
            net.infer_member(1, &x, n, &mut m3, &mut v3, Some(&t));
            assert!(bits(&m2, &m3) && bits(&v2, &v3), "{n} rows");
        }
        let n = 300;
        let x: Vec<f32> = (0..n * i).map(|_| rng.normal()).collect();
        let (mut m1, mut v1) = (vec![0.0; 3 * n * o], vec![0.0; 3 * n * o]);
        let (mut m2, mut v2) = (m1.clone(), v1.clone());
        let which = [true, false, true];
        net.infer_normalized_where(&x, n, &which, &mut m1, &mut v1, None);
        net.infer_normalized_where(&x, n, &which, &mut m2, &mut v2, Some(&t));
        assert!(close(&m1, &m2) && close(&v1, &v2));
        let (mut m3, mut v3) = (vec![0.0; n * o], vec![0.0; n * o]);
        net.infer_member(2, &x, n, &mut m3, &mut v3, Some(&t));
        assert!(bits(&m3, &m2[2 * n * o..]) && bits(&v3, &v2[2 * n * o..]));
    }
}

#[test]
fn fast_softplus_matches_the_definition() {
    let mut x = -40.0f32;
    while x < 40.0 {
        let exact = (x as f64).exp().ln_1p();
        let got = softplus(x) as f64;
        assert!((got - exact).abs() < 2e-7 * (1.0 + exact.abs()), "softplus({x}) {got} vs {exact}");
        x += 0.0137;
    }
    assert!(softplus(-100.0) >= 0.0 && softplus(-100.0) < 1e-30);
    assert_eq!(softplus(100.0), 100.0);
}

#[test]
fn clamp_stays_in_its_documented_range() {
    let (mx, mn) = (0.5f32, -10.0f32);
    let slack = (mn - mx).exp().ln_1p();
    for raw in [-1e6f32, -50.0, -10.0, -3.0, 0.0, 0.5, 3.0, 50.0, 1e6] {
        let v = clamp_logvar(raw, mx, mn);
        assert!(v >= mn && v <= mx + slack + 1e-6, "{raw} -> {v}");
    }
    // In the middle it is nearly the identity.
    assert!((clamp_logvar(-4.0, mx, mn) - -4.0).abs() < 0.02);
}

/// The member loss by hand: one row, μ = (1, 0), bounded lv = (0, ln 4), y = (0, 2):
/// errors (1, −2), `(μ − y)² e^{−lv}` = (1, 1), so `mean` 1 + `mean(lv)` ln 2 = 1.6931;
/// ∂/∂μ = 2 (μ − y) e^{−lv} / 2 = (1, −0.5).
#[test]
fn member_loss_matches_a_hand_computed_row() {
    let lay = Layout::new(1, 2, 3, 1);
    let mut w = MemberWork::new(&lay, 1);
    let (max, min) = ([10.0f32; 2], [-10.0f32; 2]);
    w.head[..4].copy_from_slice(&[1.0, 0.0, 0.0, 4f32.ln()]);
    w.logvar[..2].copy_from_slice(&[0.0, 4f32.ln()]);
    w.y[..2].copy_from_slice(&[0.0, 2.0]);
    let l = w.loss(&lay, &max, &min, 1);
    assert!((l - (1.0 + 2f32.ln())).abs() < 1e-6, "{l}");
    assert!((w.dhead[0] - 1.0).abs() < 1e-6 && (w.dhead[1] + 0.5).abs() < 1e-6);
    // ∂/∂lv = (1 − e²e^{−lv}) / 2 = 0 for both: the variance already fits the error.
    assert!(w.dhead[2].abs() < 1e-6 && w.dhead[3].abs() < 1e-6, "{:?}", &w.dhead[..4]);
}

/// The objective the training step differentiates, in f64 over the f32 forward:
/// `loss(p, max, min) + Σ_weights wd·½‖W‖²` (hidden layers, mean rows, log-variance rows).
fn objective(
    lay: &Layout,
    w: &mut MemberWork,
    p: &[f32],
    (max, min): (&[f32], &[f32]),
    decay: &[f32],
    b: usize,
) -> f64 {
    w.forward(lay, p, max, min, b);
    let mut l = w.loss(lay, max, min, b) as f64;
    let slots = lay.layers.iter().map(|l| l.weight).chain([lay.mean_weight(), lay.logvar_weight()]);
    for (s, &wd) in slots.zip(decay) {
        let sq: f64 = p[s.range()].iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        l += 0.5 * f64::from(wd) * sq;
    }
    l
}

/// The training backward (`MemberWork::loss` + `backward`) against Richardson central
/// differences: every parameter with non-zero per-layer decays, and the learned log-variance
/// bounds, with raw log-variances driven into the upper soft bound, the lower one, and the
/// middle (so both sides of the clamp's backward are exercised).
#[test]
fn training_backward_matches_finite_differences() {
    let lay = Layout::new(4, 3, 6, 2);
    let b = 7;
    let mut rng = Rng::new(3);
    let mut p: Vec<f32> = (0..lay.member_len).map(|_| 0.4 * rng.normal()).collect();
    let lb = lay.logvar_bias();
    p[lb.offset..lb.offset + 3].copy_from_slice(&[1.5, -5.0, -1.0]);
    let (max, min) = (vec![0.5f32, 0.2, 0.4], vec![-3.0f32, -3.5, -5.0]);
    let decay = [0.05f32, 0.1, 0.2, 0.3];
    let mut w = MemberWork::new(&lay, b);
    w.x.iter_mut().for_each(|v| *v = rng.normal());
    w.y.iter_mut().for_each(|v| *v = rng.normal());
    objective(&lay, &mut w, &p, (&max, &min), &decay, b);
    w.backward(&lay, &p, &decay, b);
    let (grad, dmax, dmin) = (w.grad.clone(), w.dmax.clone(), w.dmin.clone());
    // The bounds are active: some raw log-variances sit beyond each soft bound.
    let raw: Vec<f32> = w.head.chunks_exact(6).flat_map(|r| r[3..].to_vec()).collect();
    assert!(raw.iter().step_by(3).any(|&r| r > max[0]), "{raw:?}");
    assert!(raw.iter().skip(1).step_by(3).any(|&r| r < min[1]), "{raw:?}");
    let check = |what: &str, x0: &[f32], analytic: &[f32], f: &mut dyn FnMut(&[f32]) -> f64| {
        let r = check_gradient(&mut x0.to_vec(), analytic, f, 1e-2, None, 1e-3);
        assert!(r.passes(2e-4, 2e-3), "{what}: {r:?}");
    };
    check("parameters", &p, &grad, &mut |x| objective(&lay, &mut w, x, (&max, &min), &decay, b));
    check("max bound", &max, &dmax, &mut |m| objective(&lay, &mut w, &p, (m, &min), &decay, b));
    check("min bound", &min, &dmin, &mut |m| objective(&lay, &mut w, &p, (&max, m), &decay, b));
    assert!(dmax.iter().chain(&dmin).all(|g| g.abs() > 1e-6), "{dmax:?} {dmin:?}");
}
