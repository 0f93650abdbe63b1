use super::*;
use crate::sac::{CqlLagrange, SacConfig, SacMetrics};
use maple_nn::check_gradient;

/// A tiny CQL config: `S = 2`, `A = 1`, [8, 8] networks, batches of 4.
fn tiny(cc: ConservativeConfig) -> SacConfig {
    let mut cfg = SacConfig::new(2, 1);
    cfg.hidden = vec![8, 8];
    cfg.batch_size = 4;
    cfg.backup_entropy = false;
    cfg.conservative = Some(cc);
    cfg
}

/// A fixed batch of 4 rows (`S = 2`, `A = 1`) from `seed`.
fn batch(seed: u64) -> Batch {
    let mut b = Batch::new(4, 2, 1);
    let mut r = Rng::new(seed);
    let mut u = |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = r.uniform_range(-k, k));
    u(&mut b.obs, 1.0);
    u(&mut b.act, 0.9);
    u(&mut b.rew, 1.0);
    u(&mut b.next_obs, 1.0);
    b.done[1] = 1.0;
    b
}

#[test]
fn conservative_term_known_answer() {
    // Two states, N = 1 (3 candidates each), |A| = 1, so the uniform log-density is
    // log 0.5 = −ln 2 and x = q − log_w:
    //   row 0: q = [−ln 2, 1, 0.5], log_w = [−ln 2, 1, 0.5]   → x = [0, 0, 0]
    //          logsumexp = ln 3, softmax = [1/3, 1/3, 1/3];
    //   row 1: q = [−ln 2, ln 2 + 0.25, ln 3 − 1], log_w = [−ln 2, 0.25, −1] → x = [0, ln 2, ln 3]
    //          logsumexp = ln(1 + 2 + 3) = ln 6, softmax = [1/6, 2/6, 3/6].
    // q_data = [1, 3] (mean 2): diff = (ln 3 + ln 6)/2 − 2 = ln(18)/2 − 2 = 1.445_186 − 2 = −0.554_814.
    // With scale 5: dq_cand = 5 · softmax / 2 = [5/6, 5/6, 5/6, 5/12, 10/12, 15/12],
    // dq_data = −5/2 each.
    let (l2, l3) = (2f32.ln(), 3f32.ln());
    let q = [-l2, 1.0, 0.5, -l2, l2 + 0.25, l3 - 1.0];
    let w = [-l2, 1.0, 0.5, -l2, 0.25, -1.0];
    let (mut dc, mut dd) = ([0.0f32; 6], [0.0f32; 2]);
    let diff = conservative_term(&q, &w, 3, &[1.0, 3.0], 1.0, 5.0, &mut dc, &mut dd);
    assert!((diff - (18f32.ln() / 2.0 - 2.0)).abs() < 1e-6, "diff {diff}");
    assert!((diff + 0.554_814).abs() < 1e-6, "diff {diff}");
    let want = [5.0 / 6.0, 5.0 / 6.0, 5.0 / 6.0, 5.0 / 12.0, 10.0 / 12.0, 15.0 / 12.0];
    for (g, w) in dc.iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "dq_cand {dc:?}, want {want:?}");
    }
    assert_eq!(dd, [-2.5, -2.5]);
    // T = 2: T · logsumexp(x / T): row 0 → 2 ln 3; row 1 → 2 ln(1 + √2 + √3).
    let diff2 = conservative_term(&q, &w, 3, &[1.0, 3.0], 2.0, 5.0, &mut dc, &mut dd);
    let want2 = (2.0 * 3f64.ln() + 2.0 * (1.0 + 2f64.sqrt() + 3f64.sqrt()).ln()) / 2.0 - 2.0;
    assert!((diff2 as f64 - want2).abs() < 1e-6, "T = 2: {diff2} vs {want2}");
    // Huge values stay finite (max subtraction): the same rows shifted by 1e4 shift diff by 0.
    let shifted: Vec<f32> = q.iter().map(|v| v + 1e4).collect();
    let diff3 =
        conservative_term(&shifted, &w, 3, &[1e4 + 1.0, 1e4 + 3.0], 1.0, 5.0, &mut dc, &mut dd);
    assert!((diff3 - diff).abs() < 2e-3, "shifted {diff3} vs {diff}");
}

#[test]
fn conservative_term_gradient_matches_finite_differences() {
    let mut r = Rng::new(3);
    let (rows, per, up) = (3, 6, 2);
    let mut q: Vec<f32> = (0..rows * per).map(|_| r.uniform_range(-2.0, 2.0)).collect();
    let w: Vec<f32> = (0..rows * per).map(|_| r.uniform_range(-1.5, 1.5)).collect();
    let mut qd: Vec<f32> = (0..up).map(|_| r.uniform_range(-2.0, 2.0)).collect();
    let (t, scale) = (0.7, 2.5);
    let (mut dc, mut dd) = (vec![0.0; rows * per], vec![0.0; up]);
    conservative_term(&q, &w, per, &qd, t, scale, &mut dc, &mut dd);
    let (mut sc, mut sd) = (vec![0.0; rows * per], vec![0.0; up]);
    let qd0 = qd.clone();
    let res = check_gradient(
        &mut q,
        &dc,
        |x| scale as f64 * conservative_term(x, &w, per, &qd0, t, scale, &mut sc, &mut sd) as f64,
        1e-2,
        None,
        1e-3,
    );
    assert!(res.passes(1e-4, 1e-3), "∂/∂q_cand: {res:?}");
    let q0 = q.clone();
    let res = check_gradient(
        &mut qd,
        &dd,
        |x| scale as f64 * conservative_term(&q0, &w, per, x, t, scale, &mut sc, &mut sd) as f64,
        1e-2,
        None,
        1e-3,
    );
    assert!(res.passes(1e-4, 1e-3), "∂/∂q_data: {res:?}");
}

/// The Lagrange step: `∂/∂log α′ = −exp(log α′) · α_cql · mean(diff − τ)`, one Adam step (its
/// first step moves by −lr · sign(g)).
#[test]
fn alpha_prime_ascends_when_the_gap_is_exceeded() {
    // log α′ = 1, α_cql = 2, diffs 7 and 9, τ = 5: mean gap 3, α′ = e,
    // loss = −e · 2 · 3 = −6e, g = −6e < 0 → log α′ rises by lr = 0.1.
    let mut la = 1.0f32;
    let mut opt = Adam::new(AdamConfig::torch_adam(0.1), 1);
    let loss = alpha_prime_step(&mut la, &mut opt, [7.0, 9.0], 2.0, 5.0);
    assert!((loss + 6.0 * 1f32.exp()).abs() < 1e-5, "loss {loss}");
    assert!((la - 1.1).abs() < 1e-6, "log α′ {la}");
    // Below the gap it descends.
    let mut opt = Adam::new(AdamConfig::torch_adam(0.1), 1);
    alpha_prime_step(&mut la, &mut opt, [1.0, 2.0], 2.0, 5.0);
    assert!((la - 1.0).abs() < 1e-6, "log α′ {la}");
    assert_eq!(alpha_prime(100.0), 1e6);
}

/// The critics' gradient of `L_TD + α_cql · diff`, with the candidates drawn and held fixed,
/// against central differences of that loss as a function of critic 1's parameters.
#[test]
fn critic_gradient_end_to_end_matches_finite_differences() {
    let mut rng = Rng::new(5);
    let cfg = tiny(ConservativeConfig { samples: 2, ..ConservativeConfig::cql() });
    let mut sac = Sac::new(cfg, &mut rng).unwrap();
    let b = batch(6);
    let (s, a, n_real) = (2, 1, 4);
    let (down, up) = conservative_rows(ConservativeStates::All, 4, n_real);
    sac.bellman_target(&b, &mut rng);
    sac.draw_conservative_candidates(&b, down, &mut rng);
    let mut cons = sac.conservative.take().unwrap();
    let y = sac.scratch.y[..4].to_vec();
    let mut sa = vec![0.0; 4 * (s + a)];
    concat_rows(&b.obs, s, &b.act, a, 4, &mut sa);
    let rows = 4 * 3 * 2;
    let cand = Candidates {
        sa: &cons.sa[..rows * (s + a)],
        log_w: &cons.log_w[..rows],
        per_state: 6,
        up,
        temperature: 1.0,
        scale: 5.0,
    };
    let net = sac.critic_net.clone();
    let c = &mut sac.critics[0];
    let mut dq = vec![0.0; 4];
    conservative_gradient(c, &mut cons.critics[0], &net, &sa, &y, &mut dq, &cand);
    let analytic = c.arena.grad.clone();
    let mut cache = net.cache(rows);
    let (mut dc, mut dd, mut dm) = (vec![0.0; rows], vec![0.0; 4], vec![0.0; 4]);
    let loss = |p: &[f32]| {
        let q = net.forward(p, &sa, 4, &mut cache).to_vec();
        let td = loss::mse(&q, &y, None, &mut dm) as f64;
        let qc = net.forward(p, cand.sa, rows, &mut cache);
        let diff = conservative_term(qc, cand.log_w, 6, &q, 1.0, 5.0, &mut dc, &mut dd);
        td + 5.0 * diff as f64
    };
    let n = c.arena.data.len();
    let only: Vec<usize> = (0..n).step_by(7).collect();
    let res = check_gradient(&mut c.arena.data, &analytic, loss, 1e-3, Some(&only), 1e-2);
    assert!(res.checked > 15 && res.passes(2e-3, 2e-2), "{res:?}");
}

/// `ConservativeStates::Model` runs the push-down over the model rows only: the candidates'
/// states are exactly rows ≥ `n_real`, and the update's `cql_diff` is the hand-reduced value
/// over those rows (push-up over the real rows), differing from `All`'s.
#[test]
fn model_states_push_down_on_model_rows_only() {
    let cc = ConservativeConfig { samples: 2, ..ConservativeConfig::combo(1.0) };
    let b = batch(7);
    let (n_real, per) = (1, 6);
    assert_eq!(conservative_rows(ConservativeStates::Model, 4, n_real), ((1, 4), 1));
    assert_eq!(conservative_rows(ConservativeStates::Model, 4, 4), ((0, 4), 4));
    assert_eq!(conservative_rows(ConservativeStates::All, 4, 1), ((0, 4), 1));
    assert_eq!(conservative_rows(ConservativeStates::All, 4, 0), ((0, 4), 4));
    // Reproduce the update's draws on a twin agent (same seeds): target a′, then candidates.
    let mut rng = Rng::new(8);
    let mut twin = Sac::new(tiny(cc.clone()), &mut rng).unwrap();
    twin.bellman_target(&b, &mut rng);
    twin.draw_conservative_candidates(&b, (n_real, 4), &mut rng);
    let cons = twin.conservative.as_ref().unwrap();
    let rows = 3 * per;
    for r in 0..rows {
        let state = n_real + r / per;
        assert_eq!(&cons.sa[r * 3..r * 3 + 2], &b.obs[state * 2..state * 2 + 2], "row {r}");
    }
    let (obs, act): (Vec<f32>, Vec<f32>) = (0..rows)
        .map(|r| ((cons.sa[r * 3], cons.sa[r * 3 + 1]), cons.sa[r * 3 + 2]))
        .fold((vec![], vec![]), |(mut o, mut a), ((x, y), u)| {
            o.extend([x, y]);
            a.push(u);
            (o, a)
        });
    let (q1, q2) = twin.q_values(&obs, &act, rows);
    let (d1, d2) = twin.q_values(&b.obs[..2], &b.act[..1], 1);
    let diff = |q: &[f32], data: f32| {
        let lse = |i: usize| {
            let x: Vec<f64> =
                (0..per).map(|c| (q[i * per + c] - cons.log_w[i * per + c]) as f64).collect();
            let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            m + x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
        };
        (0..3).map(lse).sum::<f64>() / 3.0 - data as f64
    };
    let want = (diff(&q1, d1[0]) + diff(&q2, d2[0])) / 2.0;
    let mut rng = Rng::new(8);
    let mut sac = Sac::new(tiny(cc.clone()), &mut rng).unwrap();
    let m = sac.update_mixed(&b, n_real, &mut rng);
    assert!((m.cql_diff as f64 - want).abs() < 1e-5, "cql_diff {} vs {want}", m.cql_diff);
    let mut rng = Rng::new(8);
    let all = ConservativeConfig { states: ConservativeStates::All, ..cc.clone() };
    let mut sac_all = Sac::new(tiny(all.clone()), &mut rng).unwrap();
    let m_all = sac_all.update_mixed(&b, n_real, &mut rng);
    assert!((m_all.cql_diff - m.cql_diff).abs() > 1e-4, "All and Model agree: {m_all:?}");
    // With every row real, Model falls back to all rows: the same bits as All.
    let run = |cc: ConservativeConfig| {
        let mut rng = Rng::new(9);
        let mut sac = Sac::new(tiny(cc), &mut rng).unwrap();
        (sac.update(&b, &mut rng), sac.checkpoint().tensors)
    };
    assert_eq!(run(cc), run(all));
}

/// A one-state bandit whose data holds only the action +0.5 (reward 1, terminal): CQL pushes
/// the critic down at actions the data lacks, plain SAC on the same data much less.
#[test]
fn probe_cql_pushes_down_out_of_data_actions() {
    let train = |conservative: Option<ConservativeConfig>| {
        let mut cfg = SacConfig::new(1, 1);
        cfg.hidden = vec![32, 32];
        cfg.batch_size = 32;
        (cfg.actor_lr, cfg.critic_lr, cfg.alpha_lr) = (1e-3, 1e-3, 1e-3);
        cfg.backup_entropy = false;
        cfg.conservative = conservative;
        let mut rng = Rng::new(10);
        let mut sac = Sac::new(cfg, &mut rng).unwrap();
        let mut b = Batch::new(32, 1, 1);
        b.act.fill(0.5);
        b.rew.fill(1.0);
        b.done.fill(1.0);
        let mut last = SacMetrics::default();
        for _ in 0..1500 {
            last = sac.update(&b, &mut rng);
        }
        let q = |a: f32| {
            let (q1, q2) = sac.q_values(&[0.0], &[a], 1);
            q1[0].min(q2[0])
        };
        (q(0.5), q(-0.9), q(0.9), last)
    };
    let (data_q, far_q, near_q, m) = train(Some(ConservativeConfig::cql()));
    assert!((data_q - 1.0).abs() < 1.5, "CQL Q(0.5) = {data_q} ({m:?})");
    assert!(
        far_q < data_q - 2.0 && near_q < data_q - 1.0,
        "CQL: Q(−0.9) {far_q}, Q(0.9) {near_q}, Q(0.5) {data_q}"
    );
    let (sac_data, sac_far, _, _) = train(None);
    assert!((sac_data - 1.0).abs() < 0.1, "SAC Q(0.5) = {sac_data}");
    assert!(
        (data_q - far_q) > 4.0 * (sac_data - sac_far).abs(),
        "gap CQL {} vs SAC {}",
        data_q - far_q,
        sac_data - sac_far
    );
}

/// With the Lagrange form on, save_state → load_state → update continues bit for bit, and α′
/// moves.
#[test]
fn lagrange_state_round_trip_continues_bitwise() {
    let lag = CqlLagrange { target_gap: 0.5, ..CqlLagrange::default() };
    let cc =
        ConservativeConfig { samples: 2, lagrange: Some(lag), ..ConservativeConfig::combo(2.0) };
    let mut cfg = tiny(cc);
    cfg.actor_lr_decay_updates = Some(5);
    cfg.alpha_max = Some(1.0);
    let (b1, b2) = (batch(11), batch(12));
    let mut rng = Rng::new(13);
    let mut sac = Sac::new(cfg, &mut rng).unwrap();
    let m0 = sac.update_mixed(&b1, 2, &mut rng);
    assert!(m0.alpha_prime > 0.0 && m0.alpha_prime != 1f32.exp(), "{m0:?}");
    let dir = std::env::temp_dir().join(format!("maple-sac-cql-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.mst");
    sac.save_state(&path).unwrap();
    let mut back = Sac::load_state(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let mut rng2 = Rng::from_state(rng.state());
    let bits = |m: &SacMetrics| format!("{m:?}");
    for b in [&b2, &b1, &b2] {
        let (x, y) = (sac.update_mixed(b, 2, &mut rng), back.update_mixed(b, 2, &mut rng2));
        assert_eq!(bits(&x), bits(&y));
        assert_eq!(
            sac.conservative.as_ref().unwrap().log_alpha_prime.to_bits(),
            back.conservative.as_ref().unwrap().log_alpha_prime.to_bits()
        );
    }
    assert_eq!(sac.checkpoint().tensors, back.checkpoint().tensors);
    let from_ck = Sac::from_checkpoint(&sac.checkpoint(), &dir).unwrap();
    let la = |s: &Sac| s.conservative.as_ref().unwrap().log_alpha_prime;
    assert_eq!(la(&from_ck), la(&sac));
}
