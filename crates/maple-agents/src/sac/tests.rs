//! The baselines' SAC options off the conservative term: the deterministic backup, the α cap,
//! the actor's cosine learning rate, `target_min_q`, and configs written before the options.

use super::*;

fn tiny() -> SacConfig {
    let mut cfg = SacConfig::new(3, 2);
    cfg.hidden = vec![16, 16];
    cfg.batch_size = 8;
    cfg
}

fn batch(seed: u64) -> Batch {
    let mut b = Batch::new(8, 3, 2);
    let mut r = Rng::new(seed);
    let mut u = |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = r.uniform_range(-k, k));
    u(&mut b.obs, 1.0);
    u(&mut b.act, 0.9);
    u(&mut b.rew, 1.0);
    u(&mut b.next_obs, 1.0);
    b.done[3] = 1.0;
    b
}

#[test]
fn configs_without_the_baseline_options_read_as_the_defaults() {
    // At their defaults the options are left out of a written config (so the config.toml of
    // every earlier algorithm reads as before), and a config without them reads as the defaults.
    let v = serde_json::to_value(SacConfig::new(3, 2)).unwrap();
    for k in ["backup_entropy", "conservative", "alpha_max", "actor_lr_decay_updates"] {
        assert!(v.get(k).is_none(), "{k} is serialised at its default");
    }
    let old: SacConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old, SacConfig::new(3, 2));
    assert!(old.backup_entropy && old.conservative.is_none());
    assert_eq!((old.alpha_max, old.actor_lr_decay_updates), (None, None));
    // A partial conservative block takes the CQL defaults for the rest.
    let c: ConservativeConfig =
        serde_json::from_str(r#"{"weight": 1.0, "states": "model"}"#).unwrap();
    let want = ConservativeConfig {
        weight: 1.0,
        states: ConservativeStates::Model,
        ..ConservativeConfig::cql()
    };
    assert_eq!(c, want);
    let mut with = SacConfig::new(3, 2);
    with.conservative = Some(ConservativeConfig {
        lagrange: Some(CqlLagrange::default()),
        ..ConservativeConfig::combo(0.5)
    });
    let json = serde_json::to_string(&with).unwrap();
    assert_eq!(serde_json::from_str::<SacConfig>(&json).unwrap(), with);
}

#[test]
fn invalid_baseline_options_are_refused_by_name() {
    let field = |edit: &dyn Fn(&mut SacConfig)| {
        let mut c = tiny();
        edit(&mut c);
        match c.validate() {
            Err(SacError::Config { field, .. }) => field,
            other => panic!("accepted: {other:?}"),
        }
    };
    let cql = |edit: &dyn Fn(&mut ConservativeConfig)| {
        field(&|c: &mut SacConfig| {
            let mut cc = ConservativeConfig::cql();
            edit(&mut cc);
            c.conservative = Some(cc);
        })
    };
    assert_eq!(cql(&|c| c.weight = -1.0), "conservative.weight");
    assert_eq!(cql(&|c| c.samples = 0), "conservative.samples");
    assert_eq!(cql(&|c| c.temperature = 0.0), "conservative.temperature");
    let lag = CqlLagrange { lr: 0.0, ..CqlLagrange::default() };
    assert_eq!(cql(&|c| c.lagrange = Some(lag.clone())), "conservative.lagrange.lr");
    assert_eq!(field(&|c| c.alpha_max = Some(0.0)), "alpha_max");
    assert_eq!(field(&|c| c.actor_lr_decay_updates = Some(0)), "actor_lr_decay_updates");
    let mut ok = tiny();
    ok.conservative = Some(ConservativeConfig { weight: 0.0, ..ConservativeConfig::cql() });
    (ok.alpha_max, ok.actor_lr_decay_updates) = (Some(1.0), Some(1));
    ok.validate().unwrap();
}

/// `update` is `update_mixed(batch, batch.len)`, and without the conservative term the split
/// changes nothing.
#[test]
fn update_mixed_without_options_is_update() {
    let run = |n_real: Option<usize>| {
        let mut rng = Rng::new(1);
        let mut sac = Sac::new(tiny(), &mut rng).unwrap();
        let b = batch(2);
        let ms: Vec<SacMetrics> = (0..3)
            .map(|_| match n_real {
                None => sac.update(&b, &mut rng),
                Some(n) => sac.update_mixed(&b, n, &mut rng),
            })
            .collect();
        (ms, sac.checkpoint().tensors)
    };
    let plain = run(None);
    assert_eq!(plain.0[2].cql_diff, 0.0);
    assert_eq!(plain.0[2].alpha_prime, 0.0);
    assert_eq!(run(Some(8)), plain);
    assert_eq!(run(Some(3)), plain);
}

/// `backup_entropy = false`: `y = r + γ(1 − d) min_k Q̄_k(s′, a′)` with `a′` the update's draw
/// (reproduced by `act` from the same generator state, targets = critics after `new`).
#[test]
fn deterministic_backup_drops_the_entropy_term() {
    let b = batch(3);
    let target = |backup: bool| {
        let mut cfg = tiny();
        (cfg.init_alpha, cfg.backup_entropy) = (50.0, backup);
        let mut rng = Rng::new(4);
        let mut sac = Sac::new(cfg, &mut rng).unwrap();
        let mut again = Rng::from_state(rng.state());
        sac.bellman_target(&b, &mut rng);
        let (a_next, logp) = sac.act(&b.next_obs, 8, false, &mut again);
        let (q1, q2) = sac.q_values(&b.next_obs, &a_next, 8);
        (sac.scratch.y[..8].to_vec(), q1, q2, logp)
    };
    let (y, q1, q2, _) = target(false);
    for i in 0..8 {
        let want = b.rew[i] + 0.99 * (1.0 - b.done[i]) * q1[i].min(q2[i]);
        assert!((y[i] - want).abs() < 1e-5, "row {i}: y {} vs {want}", y[i]);
    }
    let (y_soft, .., logp) = target(true);
    for i in 0..8 {
        let want = b.rew[i] + 0.99 * (1.0 - b.done[i]) * (q1[i].min(q2[i]) - 50.0 * logp[i]);
        assert!((y_soft[i] - want).abs() < 1e-3 * want.abs().max(1.0), "row {i}");
    }
    assert_ne!(y, y_soft);
}

/// `alpha_max` holds α at the cap while the temperature loss keeps pushing it up.
#[test]
fn alpha_max_clamps_the_temperature() {
    let run = |alpha_max: Option<f32>| {
        let mut cfg = tiny();
        (cfg.target_entropy, cfg.alpha_lr, cfg.init_alpha, cfg.alpha_max) =
            (Some(10.0), 0.1, 0.5, alpha_max);
        let mut rng = Rng::new(5);
        let mut sac = Sac::new(cfg, &mut rng).unwrap();
        let b = batch(6);
        (0..20).map(|_| sac.update(&b, &mut rng).alpha).collect::<Vec<f32>>()
    };
    let free = run(None);
    assert!(free[19] > 2.0, "α should rise without the cap: {free:?}");
    let capped = run(Some(1.0));
    assert!(capped[0] < 1.0 && capped.iter().all(|&a| a <= 1.0), "{capped:?}");
    assert_eq!(capped[19], 1.0, "{capped:?}");
}

/// The cosine schedule: `actor_lr` at 0, half at `T/2`, 0 from `T` on; the update sets it on the
/// actor's Adam, so with `T = 1` the second update leaves the actor unchanged.
#[test]
fn cosine_actor_lr_schedule() {
    let mut cfg = tiny();
    cfg.actor_lr = 1e-3;
    cfg.actor_lr_decay_updates = Some(1000);
    assert_eq!(cfg.actor_lr_at(0), 1e-3);
    assert!((cfg.actor_lr_at(500) - 5e-4).abs() < 1e-10);
    assert!((cfg.actor_lr_at(250) - 1e-3 * (1.0 + 0.5f32.sqrt()) / 2.0).abs() < 1e-9);
    assert_eq!(cfg.actor_lr_at(1000), 0.0);
    assert_eq!(cfg.actor_lr_at(5000), 0.0);
    cfg.actor_lr_decay_updates = None;
    assert_eq!(cfg.actor_lr_at(5000), 1e-3);
    cfg.actor_lr_decay_updates = Some(1);
    let mut rng = Rng::new(7);
    let mut sac = Sac::new(cfg, &mut rng).unwrap();
    let (b, before) = (batch(8), sac.actor.data.clone());
    sac.update(&b, &mut rng);
    assert_eq!(sac.actor_opt.cfg.lr, 1e-3);
    let after_one = sac.actor.data.clone();
    assert_ne!(after_one, before);
    sac.update(&b, &mut rng);
    assert_eq!(sac.actor_opt.cfg.lr, 0.0);
    assert_eq!(sac.actor.data, after_one);
}

/// `target_min_q` = `min(Q̄1, Q̄2)` at `ã ~ π(·|s)`, the draws of `act` from the same generator
/// state (a fresh agent's targets equal its critics), without regrowing when it fits.
#[test]
fn target_min_q_is_the_target_twin_min_at_policy_samples() {
    let mut rng = Rng::new(9);
    let sac = Sac::new(tiny(), &mut rng).unwrap();
    let n = 40;
    let obs: Vec<f32> = (0..n * 3).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let mut scratch = sac.q_scratch(64);
    let mut out = vec![0.0; n];
    let mut again = Rng::from_state(rng.state());
    sac.target_min_q(&obs, n, &mut rng, &mut scratch, &mut out);
    let (act, _) = sac.act(&obs, n, false, &mut again);
    let (q1, q2) = sac.q_values(&obs, &act, n);
    for i in 0..n {
        assert_eq!(out[i], q1[i].min(q2[i]), "row {i}");
    }
    assert_eq!(rng.state(), again.state(), "same number of draws as act");
    assert_eq!(scratch.max_rows(), 64);
    // A larger call regrows the scratch and gives the same answer on the same draws.
    let mut small = sac.q_scratch(4);
    let (mut r1, mut r2) = (Rng::new(10), Rng::new(10));
    let mut out2 = vec![0.0; n];
    sac.target_min_q(&obs, n, &mut r1, &mut small, &mut out2);
    sac.target_min_q(&obs, n, &mut r2, &mut scratch, &mut out);
    assert_eq!(out, out2);
    assert_eq!(small.max_rows(), n);
}

/// After training steps the targets lag the critics: `target_min_q` reads the targets.
#[test]
fn target_min_q_reads_the_target_critics() {
    let mut cfg = tiny();
    cfg.tau = 0.5;
    let mut rng = Rng::new(11);
    let mut sac = Sac::new(cfg, &mut rng).unwrap();
    let b = batch(12);
    for _ in 0..5 {
        sac.update(&b, &mut rng);
    }
    let mut scratch = sac.q_scratch(8);
    let mut out = vec![0.0; 8];
    let mut again = Rng::from_state(rng.state());
    sac.target_min_q(&b.obs, 8, &mut rng, &mut scratch, &mut out);
    let (act, _) = sac.act(&b.obs, 8, false, &mut again);
    let mut sa = vec![0.0; 8 * 5];
    concat_rows(&b.obs, 3, &act, 2, 8, &mut sa);
    let mut cache = sac.critic_net.cache(8);
    let t1 = sac.critic_net.forward(&sac.critics[0].target.data, &sa, 8, &mut cache).to_vec();
    let t2 = sac.critic_net.forward(&sac.critics[1].target.data, &sa, 8, &mut cache).to_vec();
    let (q1, _) = sac.q_values(&b.obs, &act, 8);
    for i in 0..8 {
        assert_eq!(out[i], t1[i].min(t2[i]));
    }
    assert_ne!(out, q1);
}
