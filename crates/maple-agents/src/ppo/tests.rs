use super::*;

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

/// Two episodes in one sequence: the first ends by termination after 2 steps, the second
/// is cut by a time limit after 1 step (bootstrapped from V' = 4).
/// γ = 0.9, λ = 0.5:
/// δ_0 = 1 + 0.9·2 − 1 = 1.8;  δ_1 = 2 + 0 − 2 = 0;  δ_2 = 3 + 0.9·4 − 0.5 = 6.1
/// Â_2 = 6.1;  Â_1 = 0 (terminated: no carry);  Â_0 = 1.8 + 0.45·0 = 1.8
#[test]
fn gae_hand_computed() {
    let (adv, ret) = gae(
        &[1.0, 2.0, 3.0],
        &[1.0, 2.0, 0.5],
        &[2.0, 99.0, 4.0],
        &[false, true, false],
        &[false, false, true],
        0.9,
        0.5,
    )
    .unwrap();
    assert!(close(adv[0], 1.8) && close(adv[1], 0.0) && close(adv[2], 6.1), "{adv:?}");
    assert!(close(ret[0], 2.8) && close(ret[1], 2.0) && close(ret[2], 6.6), "{ret:?}");
}

/// A 3-step episode with a live chain: γ = 1, λ = 0.5, V = [0, 1, 2], r = [1, 1, 1],
/// terminated at the end. δ = [1+1−0, 1+2−1, 1+0−2] = [2, 2, −1];
/// Â_2 = −1, Â_1 = 2 + 0.5·(−1) = 1.5, Â_0 = 2 + 0.5·1.5 = 2.75.
/// With λ = 1 it is the Monte-Carlo return minus V: [3, 2−1, 1−2] = [3, 1, −1].
#[test]
fn gae_hand_computed_chain_and_monte_carlo_limit() {
    let (adv, _) = gae(
        &[1.0; 3],
        &[0.0, 1.0, 2.0],
        &[1.0, 2.0, 0.0],
        &[false, false, true],
        &[false; 3],
        1.0,
        0.5,
    )
    .unwrap();
    assert!(close(adv[0], 2.75) && close(adv[1], 1.5) && close(adv[2], -1.0), "{adv:?}");
    let (adv, _) = gae(
        &[1.0; 3],
        &[0.0, 1.0, 2.0],
        &[1.0, 2.0, 0.0],
        &[false, false, true],
        &[false; 3],
        1.0,
        1.0,
    )
    .unwrap();
    assert!(close(adv[0], 3.0) && close(adv[1], 1.0) && close(adv[2], -1.0), "{adv:?}");
    assert!(gae(&[1.0], &[], &[0.0], &[true], &[false], 1.0, 1.0).is_err());
}

/// ε = 0.2, four samples, ratios r = e^{Δlogp}:
/// 0: A = +1, r = 1.1 (inside):            loss −1.1,  grad −A·r/n = −1.1/4
/// 1: A = +1, r = 1.5 (> 1+ε, clipped):    loss −1.2,  grad 0
/// 2: A = −2, r = 0.5 (< 1−ε, clipped):    loss +1.6 (= −(−2)·0.8), grad 0
/// 3: A = −2, r = 1.5 (> 1+ε, unclipped):  loss +3.0 (= max(3.0, 2.4)), grad −A·r/n = 3/4
#[test]
fn clipped_surrogate_hand_computed() {
    let r = [1.1f32, 1.5, 0.5, 1.5];
    let logp_old = [-0.7f32, -1.2, -0.3, -2.0];
    let logp_new: Vec<f32> = r.iter().zip(&logp_old).map(|(r, o)| o + r.ln()).collect();
    let adv = [1.0, 1.0, -2.0, -2.0];
    let s = clipped_surrogate(&logp_new, &logp_old, &adv, 0.2);
    let want_loss = (-1.1 - 1.2 + 1.6 + 3.0) / 4.0;
    assert!(close(s.loss, want_loss), "{} vs {want_loss}", s.loss);
    let want = [-1.1 / 4.0, 0.0, 0.0, 3.0 / 4.0];
    for (g, w) in s.dlogp.iter().zip(want) {
        assert!(close(*g, w), "{:?}", s.dlogp);
    }
    assert!(close(s.clip_frac, 0.5));
    // The analytic gradient matches finite differences of the loss away from the kinks.
    for i in 0..4 {
        let h = 1e-3;
        let mut p = logp_new.clone();
        p[i] += h;
        let up = clipped_surrogate(&p, &logp_old, &adv, 0.2).loss;
        p[i] -= 2.0 * h;
        let dn = clipped_surrogate(&p, &logp_old, &adv, 0.2).loss;
        assert!(((up - dn) / (2.0 * h) - s.dlogp[i]).abs() < 1e-3, "sample {i}");
    }
    // At r = 1 (first epoch) the loss is −mean(A) and the gradient −A/n.
    let s = clipped_surrogate(&logp_old, &logp_old, &adv, 0.2);
    assert!(close(s.loss, 0.5) && close(s.dlogp[2], 0.5) && close(s.approx_kl, 0.0));
}

/// Clip 0.5 around V_old: sample 0 moves inside the range (unclipped), sample 1 moves past it
/// towards the target (the clipped error is larger: it is kept, with zero gradient), sample 2
/// past it away from the target (the unclipped error is larger: full gradient).
#[test]
fn clipped_value_loss_hand_computed() {
    let v_new = [1.2f32, 3.0, -1.0];
    let v_old = [1.0f32, 1.0, 0.0];
    let ret = [2.0f32, 4.0, 1.0];
    let (l, dv) = clipped_value_loss(&v_new, &v_old, &ret, Some(0.5));
    // 0: (1.2−2)² = 0.64 vs same → 0.64, grad −0.8/3
    // 1: (3−4)² = 1 vs (1.5−4)² = 6.25 → 6.25, grad 0
    // 2: (−1−1)² = 4 vs (−0.5−1)² = 2.25 → 4, grad −2/3
    assert!(close(l, 0.5 * (0.64 + 6.25 + 4.0) / 3.0), "{l}");
    assert!(close(dv[0], -0.8 / 3.0) && close(dv[1], 0.0) && close(dv[2], -2.0 / 3.0), "{dv:?}");
    let (l, dv) = clipped_value_loss(&v_new, &v_old, &ret, None);
    assert!(close(l, 0.5 * (0.64 + 1.0 + 4.0) / 3.0) && close(dv[1], -1.0 / 3.0));
}

#[test]
fn config_validation_names_the_field() {
    let bad = PpoConfig { clip_eps: 0.0, ..Default::default() };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("ppo.clip_eps"), "{e}");
    assert!(PpoConfig::default().validate().is_ok());
}
