use super::*;
use crate::sac::ReplayBuffer;
use maple_nn::check_gradient;

fn tiny() -> Td3BcConfig {
    let mut cfg = Td3BcConfig::new(3, 2);
    cfg.hidden = vec![8, 8];
    cfg.batch_size = 5;
    cfg
}

/// A normaliser that is far from the identity, so a missing or doubled normalisation shows.
fn skewed(dim: usize) -> ObsNormalizer {
    ObsNormalizer {
        mean: (0..dim).map(|j| 2.0 - j as f32).collect(),
        std: (0..dim).map(|j| 0.5 + 0.75 * j as f32).collect(),
    }
}

/// A random batch of `len` rows; observations around the [`skewed`] mean.
fn batch(cfg: &Td3BcConfig, len: usize, seed: u64) -> Batch {
    let mut rng = Rng::new(seed);
    let mut b = Batch::new(len, cfg.obs_dim, cfg.act_dim);
    for v in [&mut b.obs, &mut b.next_obs] {
        v.iter_mut().for_each(|x| *x = rng.uniform_range(-1.0, 3.0));
    }
    b.act.iter_mut().for_each(|x| *x = rng.uniform_range(-0.9, 0.9));
    b.rew.iter_mut().for_each(|x| *x = rng.uniform_range(-1.0, 1.0));
    b.done.iter_mut().for_each(|x| *x = f32::from(rng.uniform() < 0.3));
    b
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every parameter and optimiser moment of the agent, bitwise.
fn fingerprint(ag: &Td3Bc) -> Vec<Vec<u32>> {
    let mut f = vec![bits(&ag.actor.data), bits(&ag.actor_target.data)];
    f.extend([bits(&ag.actor_opt.m), bits(&ag.actor_opt.v), vec![ag.actor_opt.t as u32]]);
    for c in &ag.critics {
        f.extend([bits(&c.arena.data), bits(&c.target.data), bits(&c.opt.m), bits(&c.opt.v)]);
        f.push(vec![c.opt.t as u32]);
    }
    f.push(vec![ag.updates as u32]);
    f
}

fn tmp(test: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("maple-td3bc-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn defaults_are_the_references_and_validate_names_the_field() {
    let cfg = Td3BcConfig::new(11, 3);
    assert_eq!(cfg.hidden, vec![256, 256]);
    let consts = [cfg.gamma, cfg.tau, cfg.actor_lr, cfg.critic_lr, cfg.policy_noise];
    assert_eq!(consts, [0.99, 0.005, 3e-4, 3e-4, 0.2]);
    assert_eq!((cfg.noise_clip, cfg.policy_freq, cfg.alpha, cfg.batch_size), (0.5, 2, 2.5, 256));
    assert!(cfg.validate().is_ok());
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<Td3BcConfig>(&json).unwrap(), cfg);
    let field = |f: fn(&mut Td3BcConfig)| {
        let mut c = Td3BcConfig::new(11, 3);
        f(&mut c);
        match c.validate() {
            Err(Td3BcError::Config { field, .. }) => field,
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(field(|c| c.policy_freq = 0), "policy_freq");
    assert_eq!(field(|c| c.noise_clip = -0.1), "noise_clip");
    assert_eq!(field(|c| c.alpha = f32::NAN), "alpha");
    assert_eq!(field(|c| c.tau = 0.0), "tau");
    assert_eq!(field(|c| c.hidden = vec![]), "hidden");
    assert_eq!(field(|c| c.critic_lr = 0.0), "critic_lr");
    let bad_norm = Td3Bc::new(tiny(), ObsNormalizer::identity(4), &mut Rng::new(0));
    assert!(matches!(bad_norm, Err(Td3BcError::Config { field: "normalizer", .. })));
}

#[test]
fn actor_objective_known_answer_lambda_and_bc_mean_over_batch_and_actions() {
    // B = 2, A = 2. Q = (1, −3): mean|Q| = (1 + 3)/2 = 2, so λ = α/2 = 2.5/2 = 1.25;
    // mean Q = −1, so −λ·mean Q = 1.25.
    // π − a = (0.5, 0; 0, −1): squares 0.25, 0, 0, 1, sum 1.25, mean over B·A = 4 → 0.3125
    // (a sum over actions, mean over the batch, would give 0.625).
    // L_π = 1.25 + 0.3125 = 1.5625. ∂L/∂Q_i = −λ/B = −0.625; ∂bc/∂π = 2(π − a)/4.
    let (q, pi, act) = ([1.0, -3.0], [0.5, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]);
    let (mut dq, mut dpi) = ([0.0; 2], [0.0; 4]);
    let o = actor_objective(2.5, &q, &pi, &act, &mut dq, &mut dpi);
    assert_eq!((o.lambda, o.q_mean, o.bc, o.loss), (1.25, -1.0, 0.3125, 1.5625));
    assert_eq!(dq, [-0.625; 2]);
    assert_eq!(dpi, [0.25, 0.0, 0.0, -0.5]);
}

#[test]
fn lambda_on_the_agent_with_a_constant_critic() {
    // Critic 1's last layer: weights 0, bias −2, so Q_1 ≡ −2: λ = 2.5/|−2| = 1.25 and
    // L_π = −1.25·(−2) + bc = 2.5 + bc, with bc the mean over B·A of (π(s̄) − a)².
    let cfg = tiny();
    let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(1)).unwrap();
    let last = *ag.critic_net.layers.last().unwrap();
    last.weight.of_mut(&mut ag.critics[0].arena.data).fill(0.0);
    last.bias.of_mut(&mut ag.critics[0].arena.data).fill(-2.0);
    let b = batch(&cfg, 5, 2);
    let pi = ag.deterministic_action(&b.obs, 5);
    let bc = pi.iter().zip(&b.act).map(|(p, a)| ((p - a) as f64).powi(2)).sum::<f64>() / 10.0;
    ag.normalise_batch(&b);
    let o = ag.actor_gradient(&b.act, 5);
    assert_eq!((o.lambda, o.q_mean), (1.25, -2.0));
    assert!((o.bc as f64 - bc).abs() < 1e-6, "bc {} vs {bc}", o.bc);
    assert!((o.loss - (2.5 + o.bc)).abs() < 1e-6, "{o:?}");
}

/// `L_π` with λ fixed at `lambda`, at the actor parameters in the arena (f64 reductions).
fn actor_loss_fixed_lambda(ag: &mut Td3Bc, act: &[f32], b: usize, lambda: f32) -> f64 {
    let (s, a) = (ag.cfg.obs_dim, ag.cfg.act_dim);
    let mut cache = ag.actor_net.cache(b);
    let pi = ag.actor_net.forward(&ag.actor.data, &ag.scratch.obs[..b * s], b, &mut cache).to_vec();
    let mut sa = vec![0.0; b * (s + a)];
    concat_rows(&ag.scratch.obs, s, &pi, a, b, &mut sa);
    let mut cc = ag.critic_net.cache(b);
    let q = ag.critic_net.forward(&ag.critics[0].arena.data, &sa, b, &mut cc);
    let q_mean = q.iter().map(|&v| v as f64).sum::<f64>() / b as f64;
    let bc = pi.iter().zip(act).map(|(p, a)| ((p - a) as f64).powi(2)).sum::<f64>();
    -(lambda as f64) * q_mean + bc / (b * a) as f64
}

#[test]
fn actor_gradient_matches_finite_differences() {
    let cfg = tiny();
    let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(3)).unwrap();
    let b = batch(&cfg, 5, 4);
    ag.normalise_batch(&b);
    let o = ag.actor_gradient(&b.act, 5);
    let analytic = ag.actor.grad.clone();
    let mut x = ag.actor.data.clone();
    let base = actor_loss_fixed_lambda(&mut ag, &b.act, 5, o.lambda);
    assert!((base - o.loss as f64).abs() < 1e-5, "{base} vs {}", o.loss);
    let res = check_gradient(
        &mut x,
        &analytic,
        |x| {
            ag.actor.data.copy_from_slice(x);
            actor_loss_fixed_lambda(&mut ag, &b.act, 5, o.lambda)
        },
        3e-3,
        None,
        1e-3,
    );
    assert!(res.passes(2e-4, 2e-2), "{res:?}");
    // The check compared real gradients, not zeros.
    assert!(res.pairs.iter().filter(|p| p.0.abs() > 1e-3).count() > res.checked / 3);
}

#[test]
fn bellman_target_known_answer() {
    // γ = 0.5. Row 0: 1 + 0.5·(1 − 0)·min(3, 4) = 2.5. Row 1 (terminal): 2 + 0 = 2.
    let mut y = [0.0; 2];
    bellman_targets(&[1.0, 2.0], &[0.0, 1.0], &[3.0, 5.0], &[4.0, -1.0], 0.5, &mut y);
    assert_eq!(y, [2.5, 2.0]);
}

#[test]
fn target_smoothing_clips_the_noise_and_the_action() {
    // σ = 0.2, c = 0.5: σε = 2, −2, 0.02, 0.6, −0.6, −0.2 → noise 0.5, −0.5, 0.02, 0.5, −0.5,
    // −0.2; π̄ + noise = 1.4, −1.4, 0.02, 1.5, −1.5, 0 → clipped to [−1, 1].
    let pi = [0.9, -0.9, 0.0, 1.0, -1.0, 0.2];
    let eps = [10.0, -10.0, 0.1, 3.0, -3.0, -1.0];
    let mut out = [0.0; 6];
    smoothed_target_actions(&pi, &eps, 0.2, 0.5, &mut out);
    let want = [1.0, -1.0, 0.02, 1.0, -1.0, 0.0];
    for (o, w) in out.iter().zip(want) {
        assert!((o - w).abs() < 1e-7, "{out:?}");
    }
    // On the agent: every smoothed target action is within c of π̄(s̄′) and inside [−1, 1].
    let mut cfg = tiny();
    cfg.policy_noise = 2.0; // σ ≫ c so the noise clip binds often
    let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(5)).unwrap();
    let mut rng = Rng::new(6);
    let b = batch(&cfg, 5, 7);
    let mut x = vec![0.0; 15];
    skewed(3).apply(&b.next_obs, &mut x);
    let mut cache = ag.actor_net.cache(5);
    let pi_next = ag.actor_net.forward(&ag.actor_target.data, &x, 5, &mut cache).to_vec();
    let mut at_clip = 0;
    for _ in 0..50 {
        ag.normalise_batch(&b);
        ag.bellman_target(&b, &mut rng);
        for (a, p) in ag.scratch.a_next.iter().zip(&pi_next) {
            assert!((-1.0..=1.0).contains(a) && (a - p).abs() <= 0.5 + 1e-6, "{a} vs {p}");
            at_clip += usize::from(((a - p).abs() - 0.5).abs() < 1e-6);
        }
    }
    assert!(at_clip > 100, "the clip bound was hit only {at_clip} times of 500");
}

#[test]
fn actor_and_targets_change_only_on_every_policy_freq_th_update() {
    for freq in [2u32, 3] {
        let mut cfg = tiny();
        cfg.policy_freq = freq;
        let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(8)).unwrap();
        let mut rng = Rng::new(9);
        for k in 1..=6u64 {
            let before = fingerprint(&ag);
            let m = ag.update(&batch(&cfg, 1 + (k as usize) % 5, 10 + k), &mut rng);
            let after = fingerprint(&ag);
            let actor_step = k % u64::from(freq) == 0; // total_it counted from 1
            assert_eq!(m.actor_updated, actor_step, "update {k}, policy_freq {freq}");
            // [0] actor, [1] actor target, [5] critic 1, [6] its target, [10] critic 2,
            // [11] its target.
            for i in [0, 1, 6, 11] {
                assert_eq!(before[i] != after[i], actor_step, "update {k}: part {i}");
            }
            assert!(before[5] != after[5] && before[10] != after[10], "critics move every update");
            if !actor_step {
                assert_eq!((m.actor_loss, m.bc_loss, m.lambda), (0.0, 0.0, 0.0));
            } else {
                assert!(m.lambda > 0.0 && m.bc_loss > 0.0);
            }
        }
    }
}

#[test]
fn the_agent_reads_raw_observations_through_its_normaliser() {
    // One agent with a normaliser on raw batches, one with the identity on batches normalised
    // beforehand: same initial parameters (the normaliser draws nothing), so the same bits.
    let cfg = tiny();
    let mut raw = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(11)).unwrap();
    let mut pre = Td3Bc::new(cfg.clone(), ObsNormalizer::identity(3), &mut Rng::new(11)).unwrap();
    let (mut r1, mut r2) = (Rng::new(12), Rng::new(12));
    for k in 0..4 {
        let b = batch(&cfg, 5, 20 + k);
        let mut n = b.clone();
        skewed(3).apply(&b.obs, &mut n.obs);
        skewed(3).apply(&b.next_obs, &mut n.next_obs);
        assert_eq!(raw.update(&b, &mut r1), pre.update(&n, &mut r2));
        assert_eq!(raw.deterministic_action(&b.obs, 5), pre.deterministic_action(&n.obs, 5));
        assert_eq!(raw.q_values(&b.obs, &b.act, 5), pre.q_values(&n.obs, &b.act, 5));
    }
    assert_eq!(fingerprint(&raw), fingerprint(&pre));
}

#[test]
fn save_state_then_load_state_continues_bit_for_bit() {
    let dir = tmp("state");
    let cfg = tiny();
    let batches: Vec<Batch> = (0..6).map(|k| batch(&cfg, 1 + k % 5, 30 + k as u64)).collect();
    let mut straight = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(13)).unwrap();
    let mut rng = Rng::new(14);
    let all: Vec<Td3BcMetrics> = batches.iter().map(|b| straight.update(b, &mut rng)).collect();

    let mut first = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(13)).unwrap();
    let mut rng = Rng::new(14);
    let mut got: Vec<Td3BcMetrics> =
        batches[..3].iter().map(|b| first.update(b, &mut rng)).collect();
    let path = dir.join("td3bc.state");
    first.save_state(&path).unwrap();
    drop(first);
    let mut resumed = Td3Bc::load_state(&path).unwrap();
    assert_eq!(resumed.normalizer(), &skewed(3));
    got.extend(batches[3..].iter().map(|b| resumed.update(b, &mut rng)));
    assert_eq!(format!("{got:?}"), format!("{all:?}"));
    assert_eq!(fingerprint(&resumed), fingerprint(&straight));
    // An inference checkpoint is not a training state.
    let ck = dir.join("td3bc.safetensors");
    straight.save(&ck).unwrap();
    assert!(matches!(Td3Bc::load_state(&ck), Err(Td3BcError::State(_))));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn checkpoint_round_trip_acts_and_values_the_same() {
    let dir = tmp("ckpt");
    let cfg = tiny();
    let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(15)).unwrap();
    let mut rng = Rng::new(16);
    for k in 0..4 {
        ag.update(&batch(&cfg, 5, 40 + k), &mut rng);
    }
    let path = dir.join("td3bc.safetensors");
    ag.save(&path).unwrap();
    let back = Td3Bc::load(&path).unwrap();
    let b = batch(&cfg, 5, 50);
    assert_eq!((back.config(), back.normalizer(), back.updates()), (&cfg, &skewed(3), 4));
    assert_eq!(back.deterministic_action(&b.obs, 5), ag.deterministic_action(&b.obs, 5));
    assert_eq!(back.q_values(&b.obs, &b.act, 5), ag.q_values(&b.obs, &b.act, 5));
    assert_eq!(bits(&back.actor_target.data), bits(&ag.actor_target.data));
    assert_eq!(bits(&back.critics[1].target.data), bits(&ag.critics[1].target.data));
    let mut ck = ag.checkpoint();
    ck.tensors.remove("obs_std");
    assert!(matches!(Td3Bc::from_checkpoint(&ck, &path), Err(Td3BcError::Checkpoint(_))));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn onnx_graph_normalises_then_runs_the_actor() {
    let cfg = tiny();
    let ag = Td3Bc::new(cfg, skewed(3), &mut Rng::new(17)).unwrap();
    let g = crate::MemorylessPolicy::onnx_policy(&ag);
    assert_eq!((g.input_names(), g.output_names()), (vec!["observation"], vec!["action"]));
    // Sub, Div; 3 Gemm, 2 Relu, Tanh; the Identity naming the output.
    assert_eq!(g.node_count(), 9);
    // μ and σ (3 each) and every actor parameter: (3·8 + 8) + (8·8 + 8) + (8·2 + 2) = 122.
    assert_eq!(g.parameter_count(), 6 + 122);
    assert_eq!(ag.actor.len(), 122);
    let bytes = g.to_model("td3bc", ("maple-rs", "0"), &[]);
    for op in [&b"Sub"[..], b"Div", b"Gemm", b"Tanh"] {
        assert!(bytes.windows(op.len()).any(|w| w == op), "{}", String::from_utf8_lossy(op));
    }
}

#[test]
fn onnx_graph_computes_the_engines_action() {
    // The exported bytes, decoded and run in f64 on raw observations, give the engine's
    // deterministic action (within f32 rounding and the engine's fast tanh).
    let cfg = tiny();
    let mut ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(22)).unwrap();
    let mut rng = Rng::new(23);
    for k in 0..4 {
        ag.update(&batch(&cfg, 5, 60 + k), &mut rng);
    }
    let b = batch(&cfg, 5, 70);
    let bytes = ag.onnx_policy().to_model("td3bc", ("maple-rs", "0"), &[]);
    let got = super::onnx_eval::run(&bytes, "observation", &b.obs, 5, "action");
    let want = ag.deterministic_action(&b.obs, 5);
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!((g - *w as f64).abs() < 1e-5, "graph {g}, engine {w}");
    }
    // Without the normalisation the answer would differ: the test can see a missing Sub/Div.
    let unnormalised = Td3Bc { normalizer: ObsNormalizer::identity(3), ..ag };
    let plain = unnormalised.deterministic_action(&b.obs, 5);
    assert!(plain.iter().zip(&want).any(|(p, w)| (p - w).abs() > 1e-2));
}

#[test]
fn memoryless_act_is_the_deterministic_action_either_way() {
    let cfg = tiny();
    let ag = Td3Bc::new(cfg.clone(), skewed(3), &mut Rng::new(18)).unwrap();
    let b = batch(&cfg, 4, 19);
    let p: &dyn crate::MemorylessPolicy = &ag;
    let mut rng = Rng::new(0);
    let (det, sampled) = (p.act(&b.obs, 4, true, &mut rng), p.act(&b.obs, 4, false, &mut rng));
    assert_eq!(det, sampled);
    assert_eq!(det, ag.deterministic_action(&b.obs, 4));
    assert!(det.iter().all(|a| a.abs() < 1.0));
    assert_eq!((p.obs_dim(), p.act_dim(), p.updates()), (3, 2, 0));
}

#[test]
fn probe_one_step_bandit_learns_the_best_action_against_the_data_mean() {
    // One step, terminal: r = 1 − 4(a − 0.3)², the observation irrelevant (raw in [4, 6], so
    // the normaliser matters). Data actions U(−0.7, 0.9), mean 0.1: behaviour cloning alone
    // ends at 0.1, the Q term pulls to the maximiser 0.3. With an exact critic, Q(π) ≈ 1 so
    // λ = 2.5/1 and L_π(π) = 2.5·4(π − 0.3)² + (π − 0.1)² + const is least at
    // π = (10·0.3 + 0.1)/11 = 0.282 (the offset keeps |Q| near 1, so λ stays moderate).
    let n = 5000;
    let mut rng = Rng::new(0);
    let mut obs = vec![0.0; n];
    obs.iter_mut().for_each(|x| *x = rng.uniform_range(4.0, 6.0));
    let mut buf = ReplayBuffer::new(n, 1, 1);
    for s in &obs {
        let a = rng.uniform_range(-0.7, 0.9);
        buf.push(&[*s], &[a], 1.0 - 4.0 * (a - 0.3) * (a - 0.3), &[*s], true);
    }
    let mut cfg = Td3BcConfig::new(1, 1);
    (cfg.hidden, cfg.actor_lr, cfg.critic_lr) = (vec![32, 32], 1e-3, 1e-3);
    let norm = ObsNormalizer::from_observations(&obs, 1, 1e-3);
    assert!((norm.mean[0] - 5.0).abs() < 0.05 && (norm.std[0] - 0.578).abs() < 0.02);
    let mut ag = Td3Bc::new(cfg, norm, &mut rng).unwrap();
    let mut b = Batch::new(256, 1, 1);
    for _ in 0..1500 {
        buf.sample(256, &mut rng, &mut b);
        ag.update(&b, &mut rng);
    }
    let probe: Vec<f32> = (0..16).map(|i| 4.0 + (i as f32 + 0.5) / 8.0).collect();
    let act = ag.deterministic_action(&probe, 16);
    assert!(act.iter().all(|a| (a - 0.3).abs() < 0.1), "actions {act:?}, want 0.3 ± 0.1");
    let mean = act.iter().sum::<f32>() / 16.0;
    assert!(mean > 0.2, "mean action {mean}: the Q term did not pull away from the data's 0.1");
    // The critic learnt the reward: Q(s, 0.3) = 1, Q(s, −0.5) = 1 − 4·0.64 = −1.56.
    let (q_best, _) = ag.q_values(&probe, &[0.3; 16], 16);
    let (q_bad, _) = ag.q_values(&probe, &[-0.5; 16], 16);
    for (g, w) in q_best.iter().map(|q| (q, 1.0)).chain(q_bad.iter().map(|q| (q, -1.56))) {
        assert!((g - w).abs() < 0.2, "Q = {g}, want {w} ± 0.2");
    }
}
