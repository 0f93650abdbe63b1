use super::*;
use crate::MemorylessPolicy;
use maple_nn::check_gradient;

fn tiny(s: usize, a: usize) -> IqlConfig {
    let mut cfg = IqlConfig::new(s, a);
    cfg.hidden = vec![8, 8];
    cfg.batch_size = 16;
    cfg
}

/// A batch of `n` random transitions, some terminal.
fn random_batch(n: usize, s: usize, a: usize, rng: &mut Rng) -> Batch {
    let mut b = Batch::new(n, s, a);
    for v in [&mut b.obs, &mut b.next_obs, &mut b.act] {
        v.iter_mut().for_each(|x| *x = rng.uniform_range(-0.9, 0.9));
    }
    b.rew.iter_mut().for_each(|x| *x = rng.uniform_range(-1.0, 1.0));
    b.done.iter_mut().for_each(|x| *x = if rng.uniform() < 0.3 { 1.0 } else { 0.0 });
    b
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn tmp(test: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("maple-iql-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ------------------------------------------------------------------ pure functions

#[test]
fn expectile_loss_known_answer_and_gradient() {
    // u = [−1, 2], τ = 0.7: weights [1 − τ, τ] = [0.3, 0.7];
    // L = (0.3·1 + 0.7·4)/2 = 3.1/2 = 1.55; ∂L/∂u = 2·w·u/n = [2·0.3·(−1)/2, 2·0.7·2/2] = [−0.3, 1.4].
    let mut du = [0.0; 2];
    let l = expectile_loss(&[-1.0, 2.0], 0.7, &mut du);
    assert!((l - 1.55).abs() < 1e-6, "{l}");
    assert!((du[0] + 0.3).abs() < 1e-6 && (du[1] - 1.4).abs() < 1e-6, "{du:?}");
    assert_eq!(expectile_loss(&[], 0.7, &mut []), 0.0);
}

#[test]
fn expectile_loss_gradient_matches_finite_differences() {
    // Entries at least 0.1 away from the kink of the weight at u = 0 (h = 1e-2).
    let mut u = vec![-1.3, -0.4, -0.1, 0.15, 0.6, 2.2, -0.75, 1.05];
    let mut du = vec![0.0; u.len()];
    expectile_loss(&u, 0.7, &mut du);
    let res = check_gradient(
        &mut u,
        &du,
        |x| expectile_loss(x, 0.7, &mut vec![0.0; x.len()]) as f64,
        1e-2,
        None,
        1e-3,
    );
    assert!(res.passes(1e-5, 1e-3), "{res:?}");
}

#[test]
fn advantage_weights_known_answers_and_the_clip() {
    // β = 3: exp(0) = 1, exp(3) = 20.0855, exp(−3) = 0.049787, exp(6) = 403.43 → clipped to 100.
    let mut w = [0.0; 4];
    advantage_weights(&[0.0, 1.0, -1.0, 2.0], 3.0, 100.0, &mut w);
    let want = [1.0, 20.085_537, 0.049_787_07, 100.0];
    for (g, e) in w.iter().zip(want) {
        assert!((g - e).abs() <= 1e-5 * e, "{w:?} vs {want:?}");
    }
    // β = 0 is behaviour cloning: every weight 1.
    advantage_weights(&[5.0, -5.0], 0.0, 100.0, &mut w[..2]);
    assert_eq!(&w[..2], &[1.0, 1.0]);
}

#[test]
fn gaussian_log_prob_known_value_and_gradient_in_one_dimension() {
    // μ = 0.2, σ = 0.5 (log σ = ln 0.5 = −0.693147), a = 1.2: z = (1.2 − 0.2)/0.5 = 2;
    // log π = −½·4 − ln 0.5 − ½ ln 2π = −2 + 0.693147 − 0.918939 = −2.225791;
    // ∂/∂μ = z/σ = 2/0.5 = 4; ∂/∂log σ = z² − 1 = 3.
    let ls = [0.5f32.ln()];
    let mut lp = [0.0];
    gaussian_log_prob(&[0.2], &ls, &[1.2], &mut lp);
    assert!((lp[0] + 2.225_791).abs() < 1e-5, "{lp:?}");
    let (mut dm, mut dls) = ([0.0], [0.0]);
    gaussian_log_prob_backward(&[0.2], &ls, &[1.2], &[1.0], &mut dm, &mut dls);
    assert!((dm[0] - 4.0).abs() < 1e-5 && (dls[0] - 3.0).abs() < 1e-5, "{dm:?} {dls:?}");
}

#[test]
fn gaussian_log_prob_gradient_matches_finite_differences() {
    let (n, d) = (3, 2);
    let mut rng = Rng::new(3);
    let act: Vec<f32> = (0..n * d).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let dlogp = [0.7, -1.2, 0.4];
    // x = [μ (n·d) | log σ (d)].
    let mut x: Vec<f32> = (0..n * d).map(|_| rng.uniform_range(-0.8, 0.8)).collect();
    x.extend([-0.3, 0.4]);
    let (mut dm, mut dls) = (vec![0.0; n * d], vec![0.0; d]);
    gaussian_log_prob_backward(&x[..n * d], &x[n * d..], &act, &dlogp, &mut dm, &mut dls);
    let analytic: Vec<f32> = dm.iter().chain(&dls).copied().collect();
    let loss = |x: &[f32]| {
        let mut lp = [0.0; 3];
        gaussian_log_prob(&x[..n * d], &x[n * d..], &act, &mut lp);
        lp.iter().zip(dlogp).map(|(l, g)| (l * g) as f64).sum::<f64>()
    };
    let res = check_gradient(&mut x, &analytic, loss, 1e-2, None, 1e-3);
    assert!(res.passes(1e-4, 1e-3), "{res:?}");
}

#[test]
fn cosine_schedule_values() {
    // lr_t = 3e-4·(1 + cos(π·min(t, T)/T))/2: t = 0 → 3e-4; t = T/2 → cos(π/2) = 0 → 1.5e-4;
    // t = T → cos(π) = −1 → 0; past T it stays 0.
    let t_big = Some(1000);
    assert_eq!(cosine_lr(3e-4, 0, t_big), 3e-4);
    assert!((cosine_lr(3e-4, 500, t_big) - 1.5e-4).abs() < 1e-10);
    assert_eq!(cosine_lr(3e-4, 1000, t_big), 0.0);
    assert_eq!(cosine_lr(3e-4, 5000, t_big), 0.0);
    // t = T/4: (1 + cos(π/4))/2 = (1 + 0.707107)/2 = 0.853553.
    assert!((cosine_lr(3e-4, 250, t_big) - 3e-4 * 0.853_553).abs() < 1e-9);
    assert_eq!(cosine_lr(3e-4, 123, None), 3e-4);
}

#[test]
fn the_agent_applies_the_cosine_rate_at_each_update() {
    let mut cfg = tiny(2, 1);
    cfg.actor_lr_decay_updates = Some(2);
    let mut rng = Rng::new(0);
    let mut iql = Iql::new(cfg, &mut rng).unwrap();
    let b = random_batch(16, 2, 1, &mut rng);
    // Update 0 uses 3e-4, update 1 uses 3e-4·(1 + cos(π/2))/2 = 1.5e-4, update 2 and on 0.
    let mut seen = vec![];
    for _ in 0..3 {
        iql.update(&b, &mut rng);
        seen.push(iql.actor_opt.cfg.lr);
    }
    assert_eq!(seen[0], 3e-4);
    assert!((seen[1] - 1.5e-4).abs() < 1e-10, "{seen:?}");
    assert_eq!(seen[2], 0.0);
    // At lr 0 the actor does not move; and the update draws nothing from `rng`.
    let (before, state) = (iql.actor.data.clone(), rng.state());
    iql.update(&b, &mut rng);
    assert_eq!(bits(&before), bits(&iql.actor.data));
    assert_eq!(rng.state(), state);
}

// ------------------------------------------------------------------ the actor loss

/// The actor loss recomputed from scratch at parameters `x` (no backward code involved).
fn actor_loss_at(iql: &Iql, x: &[f32], obs: &[f32], act: &[f32], w: &[f32]) -> f64 {
    let (a, n) = (iql.cfg.act_dim, w.len());
    let mut cache = iql.actor_net.cache(n);
    let mean = iql.actor_net.forward(x, obs, n, &mut cache);
    let (mut ls, mut pass) = (vec![0.0; a], vec![0.0; a]);
    let raw = iql.log_std.of(x);
    clamp_log_std(raw, iql.cfg.log_std_min, iql.cfg.log_std_max, &mut ls, &mut pass);
    let mut lp = vec![0.0; n];
    gaussian_log_prob(mean, &ls, act, &mut lp);
    -lp.iter().zip(w).map(|(l, w)| (l * w) as f64).sum::<f64>() / n as f64
}

#[test]
fn actor_loss_gradient_matches_finite_differences() {
    let (s, a, n) = (3, 2, 6);
    let mut rng = Rng::new(11);
    let mut iql = Iql::new(tiny(s, a), &mut rng).unwrap();
    // A non-zero log σ (one entry clamped at the top: raw 2.5 > 2, so its gradient is 0).
    let ls = iql.log_std;
    iql.actor.view_mut(ls).copy_from_slice(&[-0.4, 2.5]);
    let b = random_batch(n, s, a, &mut rng);
    let w: Vec<f32> = (0..n).map(|_| rng.uniform_range(0.1, 3.0)).collect();
    iql.scratch.w[..n].copy_from_slice(&w);
    let l = iql.actor_gradient(&b.obs, &b.act, n);
    let mut x = iql.actor.data.clone();
    assert!((l as f64 - actor_loss_at(&iql, &x, &b.obs, &b.act, &w)).abs() < 1e-5);
    let analytic = iql.actor.grad.clone();
    assert_eq!(analytic[ls.offset + 1], 0.0, "clamped log σ passes no gradient");
    assert!(analytic[ls.offset].abs() > 1e-3, "the free log σ has a gradient");
    // Every parameter but the clamped log σ (whose finite difference is 0 anyway).
    let idx: Vec<usize> = (0..x.len()).filter(|&i| i != ls.offset + 1).collect();
    let res = check_gradient(
        &mut x,
        &analytic,
        |x| actor_loss_at(&iql, x, &b.obs, &b.act, &w),
        3e-3,
        Some(&idx),
        1e-3,
    );
    assert!(res.passes(2e-4, 2e-2), "{res:?}");
    let nonzero = res.pairs.iter().filter(|p| p.0.abs() > 1e-4).count();
    assert!(nonzero > idx.len() / 2, "{nonzero} of {} gradients non-zero", idx.len());
}

// ------------------------------------------------------------------ probes

/// `n` copies of each one-step transition `(s = 0, a_k, r_k, terminal)`.
fn one_state_two_actions(n: usize) -> Batch {
    let mut b = Batch::new(2 * n, 1, 1);
    for i in 0..2 * n {
        let k = i % 2;
        b.act[i] = [-0.5, 0.5][k];
        b.rew[i] = [0.0, 1.0][k];
        b.done[i] = 1.0;
    }
    b
}

fn probe_config() -> IqlConfig {
    let mut cfg = IqlConfig::new(1, 1);
    cfg.hidden = vec![32, 32];
    cfg.batch_size = 64;
    (cfg.actor_lr, cfg.critic_lr, cfg.value_lr) = (1e-3, 1e-3, 1e-3);
    cfg.actor_lr_decay_updates = None;
    cfg
}

fn train(cfg: IqlConfig, batch: &Batch, updates: usize, seed: u64) -> Iql {
    let mut rng = Rng::new(seed);
    let mut iql = Iql::new(cfg, &mut rng).unwrap();
    for _ in 0..updates {
        iql.update(batch, &mut rng);
    }
    iql
}

#[test]
fn probe_value_converges_to_the_expectile_of_q() {
    // Q(s, −0.5) → 0, Q(s, 0.5) → 1 (terminal); V minimises ½(1 − τ)V² + ½τ(1 − V)², whose
    // stationary point (1 − τ)V = τ(1 − V) is V = τ = 0.7, not the mean 0.5.
    let iql = train(probe_config(), &one_state_two_actions(32), 3000, 1);
    let (q1, q2) = iql.q_values(&[0.0, 0.0], &[-0.5, 0.5], 2);
    for (q, want) in [(q1[0], 0.0), (q2[0], 0.0), (q1[1], 1.0), (q2[1], 1.0)] {
        assert!((q - want).abs() < 0.05, "Q = {q1:?} {q2:?}");
    }
    let v = iql.values(&[0.0], 1)[0];
    assert!((v - 0.7).abs() < 0.1, "V(s) = {v}, want the 0.7-expectile 0.7");
}

#[test]
fn probe_policy_picks_the_better_data_action() {
    // With V = 0.7: weights exp(3·(1 − 0.7)) = e^0.9 = 2.459603 for a = 0.5 and
    // exp(3·(0 − 0.7)) = e^−2.1 = 0.122456 for a = −0.5; the weighted Gaussian MLE of the mean
    // is 0.5·(2.459603 − 0.122456)/(2.459603 + 0.122456) = 0.5·2.337147/2.582059 = 0.45257.
    let iql = train(probe_config(), &one_state_two_actions(32), 3000, 2);
    let a = Iql::act(&iql, &[0.0], 1, true, &mut Rng::new(0))[0];
    assert!(a > 0.2, "deterministic action {a} should lean towards the rewarded 0.5");
    assert!((a - 0.45257).abs() < 0.03, "deterministic action {a}, want the weighted mean 0.45257");
    // Plain behaviour cloning (β = 0) would sit at the data mean 0.
    let mut bc = probe_config();
    bc.beta = 0.0;
    let iql = train(bc, &one_state_two_actions(32), 3000, 2);
    let a = Iql::act(&iql, &[0.0], 1, true, &mut Rng::new(0))[0];
    assert!(a.abs() < 0.1, "behaviour cloning's action {a} should be the data mean 0");
}

#[test]
fn probe_critic_bootstraps_gamma_times_the_next_value() {
    // s = 0 → s′ = 1 with r = 0 (not terminal), s = 1 → terminal with r = 1; one action each,
    // so V(1) = Q(1, a) = 1 and Q(0, a) = 0 + γ·V(1) = 0.9.
    let mut b = Batch::new(64, 1, 1);
    for i in 0..64 {
        let k = i % 2;
        (b.obs[i], b.next_obs[i]) = ([0.0, 1.0][k], [1.0, 1.0][k]);
        (b.rew[i], b.done[i]) = ([0.0, 1.0][k], [0.0, 1.0][k]);
    }
    let mut cfg = probe_config();
    cfg.gamma = 0.9;
    let iql = train(cfg, &b, 3000, 3);
    let (q1, q2) = iql.q_values(&[0.0, 1.0], &[0.0, 0.0], 2);
    for (q, want) in [(q1[0], 0.9), (q2[0], 0.9), (q1[1], 1.0), (q2[1], 1.0)] {
        assert!((q - want).abs() < 0.05, "Q = {q1:?} {q2:?}");
    }
}

// ------------------------------------------------------------------ save, load, export

fn fingerprint(iql: &Iql) -> Vec<Vec<u32>> {
    let mut v = vec![bits(&iql.actor.data), bits(&iql.value.data)];
    for c in &iql.critics {
        v.extend([bits(&c.arena.data), bits(&c.target.data), bits(&c.opt.m), bits(&c.opt.v)]);
    }
    v.extend([bits(&iql.actor_opt.m), bits(&iql.actor_opt.v), bits(&iql.value_opt.v)]);
    v.push(vec![iql.updates as u32, iql.actor_opt.t as u32, iql.value_opt.t as u32]);
    v
}

#[test]
fn save_state_load_state_continues_bit_for_bit() {
    let cfg = IqlConfig { actor_lr_decay_updates: Some(10), ..tiny(3, 2) };
    let mut rng = Rng::new(4);
    let batches: Vec<Batch> = (0..6).map(|k| random_batch(4 + 2 * k, 3, 2, &mut rng)).collect();
    let mut straight = Iql::new(cfg.clone(), &mut Rng::new(9)).unwrap();
    let mut metrics = vec![];
    for b in &batches {
        metrics.push(straight.update(b, &mut rng));
    }
    let mut first = Iql::new(cfg, &mut Rng::new(9)).unwrap();
    for b in &batches[..3] {
        first.update(b, &mut rng);
    }
    let path = tmp("state").join("iql.state");
    first.save_state(&path).unwrap();
    let mut resumed = Iql::load_state(&path).unwrap();
    assert_eq!(fingerprint(&resumed), fingerprint(&first));
    for (b, m) in batches[3..].iter().zip(&metrics[3..]) {
        let got = resumed.update(b, &mut rng);
        assert_eq!(format!("{got:?}"), format!("{m:?}"));
    }
    assert_eq!(fingerprint(&resumed), fingerprint(&straight));
    // An inference checkpoint is not a training state.
    let ck = tmp("state").join("iql.safetensors");
    straight.save(&ck).unwrap();
    assert!(matches!(Iql::load_state(&ck), Err(IqlError::State(_))));
    std::fs::remove_dir_all(tmp("state")).ok();
}

#[test]
fn checkpoint_round_trip_acts_and_values_the_same() {
    let mut rng = Rng::new(5);
    let mut iql = Iql::new(tiny(3, 2), &mut rng).unwrap();
    for _ in 0..3 {
        let b = random_batch(16, 3, 2, &mut rng);
        iql.update(&b, &mut rng);
    }
    let path = tmp("ck").join("iql.safetensors");
    iql.save(&path).unwrap();
    let back = Iql::load(&path).unwrap();
    assert_eq!(back.config(), iql.config());
    assert_eq!(back.updates(), 3);
    let obs = [0.1, -0.2, 0.3, 0.5, 0.0, -0.7];
    assert_eq!(back.act(&obs, 2, true, &mut rng), iql.act(&obs, 2, true, &mut rng));
    assert_eq!(back.values(&obs, 2), iql.values(&obs, 2));
    let act = [0.2, -0.1, 0.0, 0.4];
    assert_eq!(back.q_values(&obs, &act, 2), iql.q_values(&obs, &act, 2));
    assert_eq!(bits(&back.actor.data), bits(&iql.actor.data));
    for (c, d) in back.critics.iter().zip(&iql.critics) {
        assert_eq!(bits(&c.target.data), bits(&d.target.data));
    }
    std::fs::remove_dir_all(tmp("ck")).ok();
}

#[test]
fn acting_is_clipped_and_the_onnx_graph_names_its_ends() {
    let mut rng = Rng::new(6);
    let mut iql = Iql::new(tiny(3, 2), &mut rng).unwrap();
    // σ = e² ≈ 7.4 makes most samples leave [−1, 1]; they must come back clipped.
    let ls = iql.log_std;
    iql.actor.view_mut(ls).fill(2.0);
    let obs = vec![0.3; 3 * 50];
    let a = MemorylessPolicy::act(&iql, &obs, 50, false, &mut rng);
    assert!(a.iter().all(|x| x.abs() <= 1.0) && a.iter().any(|x| x.abs() == 1.0));
    let det = MemorylessPolicy::act(&iql, &obs[..3], 1, true, &mut rng);
    let mut cache = iql.actor_net.cache(1);
    let mean = iql.actor_net.forward(&iql.actor.data, &obs[..3], 1, &mut cache);
    assert_eq!(det, mean.to_vec(), "the deterministic action is the (tanh) mean");
    let g = iql.onnx_policy();
    assert_eq!(g.input_names(), ["observation"]);
    assert_eq!(g.output_names(), ["action"]);
    // All of the MLP, not log σ: (3·8 + 8) + (8·8 + 8) + (8·2 + 2) = 32 + 72 + 18 = 122.
    assert_eq!(g.parameter_count(), 122);
    assert_eq!(iql.actor.len(), 122 + 2);
    // 3 Gemm + 2 Relu + Tanh + the Identity renaming the output.
    assert_eq!(g.node_count(), 7);
}

#[test]
fn same_seed_same_bits() {
    let run = || {
        let mut rng = Rng::new(8);
        let mut iql = Iql::new(tiny(2, 2), &mut rng).unwrap();
        for _ in 0..4 {
            let b = random_batch(16, 2, 2, &mut rng);
            iql.update(&b, &mut rng);
        }
        fingerprint(&iql)
    };
    assert_eq!(run(), run());
}

#[test]
fn invalid_configs_name_the_field() {
    let field = |cfg: IqlConfig| match Iql::new(cfg, &mut Rng::new(0)) {
        Err(IqlError::Config { field, .. }) => field,
        other => panic!("expected a config error, got {other:?}"),
    };
    let base = tiny(2, 1);
    assert_eq!(field(IqlConfig { expectile: 1.0, ..base.clone() }), "expectile");
    assert_eq!(field(IqlConfig { beta: -1.0, ..base.clone() }), "beta");
    assert_eq!(field(IqlConfig { max_weight: 0.0, ..base.clone() }), "max_weight");
    assert_eq!(field(IqlConfig { value_lr: 0.0, ..base.clone() }), "value_lr");
    assert_eq!(field(IqlConfig { tau: 0.0, ..base.clone() }), "tau");
    assert_eq!(field(IqlConfig { hidden: vec![], ..base.clone() }), "hidden");
    let decay = IqlConfig { actor_lr_decay_updates: Some(0), ..base.clone() };
    assert_eq!(field(decay), "actor_lr_decay_updates");
    assert_eq!(field(IqlConfig { log_std_min: 3.0, ..base }), "log_std_min");
}

#[test]
fn defaults_are_the_reference_values() {
    let c = IqlConfig::new(17, 6);
    assert_eq!((c.hidden.clone(), c.batch_size), (vec![256, 256], 256));
    assert_eq!((c.gamma, c.tau, c.expectile, c.beta, c.max_weight), (0.99, 0.005, 0.7, 3.0, 100.0));
    assert_eq!((c.actor_lr, c.critic_lr, c.value_lr), (3e-4, 3e-4, 3e-4));
    assert_eq!((c.log_std_min, c.log_std_max), (-5.0, 2.0));
    assert_eq!(c.actor_lr_decay_updates, Some(1_000_000));
    assert_eq!(c.init, Init::Orthogonal { gain: std::f32::consts::SQRT_2 });
    c.validate().unwrap();
}

/// By default every dense weight is orthogonal with gain √2 (`Wᵀ W = 2 I` for the tall first
/// layers, `W Wᵀ = 2 I` for the wide heads) and every bias zero; a config written before the
/// setting (no `init` key) reads as the PyTorch initialiser it was built with.
#[test]
fn networks_start_orthogonal_and_older_configs_read_torch_linear() {
    let iql =
        Iql::new(IqlConfig { hidden: vec![16, 16], ..IqlConfig::new(3, 2) }, &mut Rng::new(1))
            .unwrap();
    let ck = iql.checkpoint();
    let mut weights = 0;
    for (name, (shape, v)) in &ck.tensors {
        if name.ends_with(".bias") {
            assert!(v.iter().all(|&x| x == 0.0), "{name}");
            continue;
        }
        if shape.len() != 2 {
            continue;
        }
        weights += 1;
        let (rows, cols) = (shape[0], shape[1]);
        let (k, n) = (rows.min(cols), rows.max(cols));
        let at = |i: usize, t: usize| if rows <= cols { v[i * cols + t] } else { v[t * cols + i] };
        for i in 0..k {
            for j in 0..k {
                let dot: f32 = (0..n).map(|t| at(i, t) * at(j, t)).sum();
                let want = if i == j { 2.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-4, "{name} ({i}, {j}): {dot}");
            }
        }
    }
    assert!(weights >= 6, "actor, V and two critics, 3 layers each: {weights} weights");
    let json = serde_json::to_string(&IqlConfig::new(3, 2)).unwrap();
    let mut older: serde_json::Value = serde_json::from_str(&json).unwrap();
    older.as_object_mut().unwrap().remove("init");
    let older: IqlConfig = serde_json::from_value(older).unwrap();
    assert_eq!(older.init, Init::TorchLinear);
}
