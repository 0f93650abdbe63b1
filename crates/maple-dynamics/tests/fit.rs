//! Fitting on a linear-Gaussian system with known truth: recovery of means and variances,
//! elites, bounds, determinism, save/load, the inference path against the training forward.
#![allow(clippy::needless_range_loop)] // index loops mirror the formulas

mod common;

use std::sync::OnceLock;

use common::{SYS, bits, small_config, temp_dir};
use maple_core::Rng;
use maple_dynamics::{
    DynamicsConfig, Ensemble, FitObserver, FitReport, MemberSet, Penalty, Silent, StopReason,
    TrainingData, fit, penalty_of, testing,
};

struct Fitted {
    data: TrainingData,
    model: Ensemble,
    report: FitReport,
}

/// One fit shared by the tests of this file: 5 members, 2 × 48 swish, 6,000 transitions.
fn fitted() -> &'static Fitted {
    static F: OnceLock<Fitted> = OnceLock::new();
    F.get_or_init(|| {
        let t = SYS.sample(6000, 1);
        let data = TrainingData::from_transitions(&t, false).unwrap();
        let cfg = DynamicsConfig { patience: 8, ..small_config(5, 3, 80) };
        let (model, report) = fit(&data, &cfg, &mut Silent).unwrap();
        Fitted { data, model, report }
    })
}

#[test]
fn linear_gaussian_means_and_variances_recover_the_truth() {
    let f = fitted();
    let test = SYS.sample(2000, 99);
    let n = test.rewards.len();
    let pred = f.model.predict(&test.observations, &test.actions, n).unwrap();
    let o = 4;
    // Per output dim: RMS error of the elite-averaged mean against the noise-free truth, and
    // the average predicted std against the true noise std.
    let mut sq = [0.0f64; 4];
    let mut sd = [0.0f64; 4];
    let elites = f.model.elites();
    for r in 0..n {
        let (m, rew) = SYS.mean(test.observation(r), test.action(r));
        let truth = [rew, m[0], m[1], m[2]];
        for j in 0..o {
            let mut mu = 0.0f64;
            for &k in elites {
                mu += pred.member_mean(k)[r * o + j] as f64 / elites.len() as f64;
                sd[j] += (0.5 * pred.member_logvar(k)[r * o + j] as f64).exp()
                    / (elites.len() * n) as f64;
            }
            sq[j] += (mu - truth[j] as f64).powi(2) / n as f64;
        }
    }
    let true_sd = [SYS.sigma_r, SYS.sigma_s[0], SYS.sigma_s[1], SYS.sigma_s[2]];
    for j in 0..o {
        let rms = sq[j].sqrt();
        let rel = sd[j] / true_sd[j] as f64;
        eprintln!(
            "dim {j}: mean RMS error {rms:.4} (σ {}), predicted σ / true σ = {rel:.3}",
            true_sd[j]
        );
        // Means: within a third of the noise std of the truth.
        assert!(rms < 0.35 * true_sd[j] as f64, "dim {j}: mean RMS error {rms}");
        // Variances: predicted std within 15 % of the true std.
        assert!((rel - 1.0).abs() < 0.15, "dim {j}: predicted/true std {rel}");
    }
}

#[test]
fn elites_are_exactly_the_lowest_holdout_members() {
    let f = fitted();
    let r = &f.report;
    assert_eq!(r.elites.len(), 3);
    // Recompute every member's holdout MSE from the saved holdout rows.
    let d = &f.data;
    let (s, a) = (d.obs_dim, d.act_dim);
    let h = r.holdout_indices.len();
    assert_eq!(h, r.holdout_rows);
    assert_eq!(h, 1000, "min(0.2·6000, 1000)");
    let mut obs = Vec::new();
    let mut act = Vec::new();
    let mut y = Vec::new();
    for &i in &r.holdout_indices {
        obs.extend_from_slice(&d.inputs[i * (s + a)..i * (s + a) + s]);
        act.extend_from_slice(&d.inputs[i * (s + a) + s..(i + 1) * (s + a)]);
        y.extend_from_slice(&d.targets[i * (1 + s)..(i + 1) * (1 + s)]);
    }
    let pred = f.model.predict(&obs, &act, h).unwrap();
    let mse: Vec<f64> = (0..5)
        .map(|k| {
            let m = pred.member_mean(k);
            let mut e = 0.0f64;
            for row in 0..h {
                for j in 0..1 + s {
                    // Means are [r, s′]; targets [r, Δs].
                    let add = if j == 0 { 0.0 } else { obs[row * s + j - 1] };
                    e += ((m[row * (1 + s) + j] - add - y[row * (1 + s) + j]) as f64).powi(2);
                }
            }
            e / (h * (1 + s)) as f64
        })
        .collect();
    for k in 0..5 {
        let rel = (mse[k] - r.final_holdout_mse[k] as f64).abs() / mse[k];
        assert!(rel < 1e-4, "member {k}: {} vs {}", mse[k], r.final_holdout_mse[k]);
    }
    let worst_elite = r.elites.iter().map(|&e| r.final_holdout_mse[e]).fold(0.0f32, f32::max);
    for k in (0..5).filter(|k| !r.elites.contains(k)) {
        assert!(r.final_holdout_mse[k] >= worst_elite, "non-elite {k} beats an elite");
    }
    // Best first.
    assert!(r.elites.windows(2).all(|w| r.final_holdout_mse[w[0]] <= r.final_holdout_mse[w[1]]));
    // The restored snapshot is the one of the best epoch.
    for k in 0..5 {
        let at_best = r.holdout_mse[r.best_epoch[k]][k];
        assert_eq!(at_best.to_bits(), r.final_holdout_mse[k].to_bits(), "member {k}");
        let min = r.holdout_mse.iter().map(|e| e[k]).fold(f32::INFINITY, f32::min);
        assert_eq!(min, at_best, "threshold 0: the best epoch is the minimum");
    }
}

#[test]
fn log_variance_stays_inside_its_bounds() {
    let f = fitted();
    let (max, min) = f.model.logvar_bounds();
    let mut rng = Rng::new(3);
    // Ordinary inputs and inputs 100 times outside the data.
    for scale in [1.0f32, 100.0] {
        let n = 500;
        let obs: Vec<f32> = (0..n * 3).map(|_| scale * rng.normal()).collect();
        let act: Vec<f32> = (0..n * 2).map(|_| scale * rng.normal()).collect();
        let pred = f.model.predict(&obs, &act, n).unwrap();
        for (i, &lv) in pred.logvar.iter().enumerate() {
            let j = i % 4;
            // The double softplus clamp may exceed max by at most softplus(min − max).
            let slack = ((min[j] - max[j]) as f64).exp().ln_1p() as f32;
            assert!(
                lv >= min[j] && lv <= max[j] + slack + 1e-6,
                "lv {lv} not in [{}, {}]",
                min[j],
                max[j]
            );
        }
    }
    // The learned bounds moved from their initial values and stay ordered.
    for j in 0..4 {
        assert!(max[j] > min[j]);
        assert!(max[j] != 0.5 || min[j] != -10.0);
    }
}

#[test]
fn save_load_reproduces_predictions_bitwise() {
    let f = fitted();
    let dir = temp_dir("saveload");
    let path = dir.join("ens.safetensors");
    f.model.save(&path, Some("abc123")).unwrap();
    let (back, fp) = Ensemble::load(&path).unwrap();
    assert_eq!(fp.as_deref(), Some("abc123"));
    assert_eq!(back.elites(), f.model.elites());
    assert_eq!(back.config(), f.model.config());
    assert_eq!(bits(&testing::parameters(&back)), bits(&testing::parameters(&f.model)));
    let t = SYS.sample(777, 5);
    let p1 = f.model.predict(&t.observations, &t.actions, 777).unwrap();
    let p2 = back.predict(&t.observations, &t.actions, 777).unwrap();
    assert_eq!(bits(&p1.mean), bits(&p2.mean));
    assert_eq!(bits(&p1.logvar), bits(&p2.logvar));
    // No temporary file left behind.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fast_inference_matches_the_training_forward() {
    // The fitted small model, and an untrained official-size one (4 × 200, 20 members) with
    // Hopper dims, on row counts that are not multiples of the block size.
    let f = fitted();
    let mut cfg =
        DynamicsConfig { max_epochs: Some(1), holdout_rows: Some(50), ..Default::default() };
    cfg.seed = 11;
    let t = hopper_like(300, 4);
    let big =
        fit(&TrainingData::from_transitions(&t, false).unwrap(), &cfg, &mut Silent).unwrap().0;
    for (model, n) in [(&f.model, 1031usize), (&big, 333)] {
        let d = model.obs_dim() + model.act_dim();
        let o = model.out_dim();
        let k = model.members();
        let mut rng = Rng::new(8);
        let x: Vec<f32> = (0..n * d).map(|_| rng.normal()).collect();
        let mut mean = vec![0.0; k * n * o];
        let mut lv = vec![0.0; k * n * o];
        model.forward_standardised(&x, n, &mut mean, &mut lv).unwrap();
        let mut worst = 0.0f32;
        for e in 0..k {
            let (tm, tl) = testing::training_forward(model, e, &x, n);
            for i in 0..n * o {
                worst = worst.max((tm[i] - mean[e * n * o + i]).abs() / (1.0 + tm[i].abs()));
                worst = worst.max((tl[i] - lv[e * n * o + i]).abs() / (1.0 + tl[i].abs()));
            }
        }
        assert!(worst <= 1e-5, "inference vs training forward: {worst}");
    }
}

/// Hopper-shaped random transitions (obs 11, act 3).
fn hopper_like(n: usize, seed: u64) -> maple_data::Transitions {
    let mut rng = Rng::new(seed);
    let obs: Vec<f32> = (0..n * 11).map(|_| rng.normal()).collect();
    let next: Vec<f32> = obs.iter().map(|o| 0.9 * o + 0.1 * rng.normal()).collect();
    maple_data::Transitions {
        obs_dim: 11,
        act_dim: 3,
        observations: obs,
        actions: (0..n * 3).map(|_| rng.uniform_range(-1.0, 1.0)).collect(),
        next_observations: next,
        rewards: (0..n).map(|_| rng.normal()).collect(),
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    }
}

#[test]
fn fit_is_bitwise_deterministic_for_a_seed_whatever_the_thread_count() {
    let t = SYS.sample(1500, 2);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = small_config(4, 2, 3);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| fit(&data, &cfg, &mut Silent).unwrap())
    };
    let (m1, r1) = run(2);
    let (m2, r2) = run(2);
    let (m3, r3) = run(1);
    let p = bits(&testing::parameters(&m1));
    assert_eq!(p, bits(&testing::parameters(&m2)), "same seed, same threads");
    assert_eq!(p, bits(&testing::parameters(&m3)), "same seed, 1 vs 2 threads");
    for r in [&r2, &r3] {
        assert_eq!(r.train_loss, r1.train_loss);
        assert_eq!(r.holdout_mse, r1.holdout_mse);
        assert_eq!(r.elites, r1.elites);
    }
    // Another seed gives another model.
    let other = fit(&data, &DynamicsConfig { seed: 8, ..cfg.clone() }, &mut Silent).unwrap().0;
    assert_ne!(p, bits(&testing::parameters(&other)));
}

#[test]
fn early_stopping_stops_after_patience_epochs_without_improvement() {
    // An impossible improvement threshold: only the first epoch (from the initial 1e10)
    // improves, so the fit stops after 1 + (patience + 1) epochs.
    let t = SYS.sample(800, 3);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg =
        DynamicsConfig { improvement_threshold: 0.9999, patience: 2, ..small_config(3, 2, 50) };
    let (_, r) = fit(&data, &cfg, &mut Silent).unwrap();
    assert_eq!(r.stop, StopReason::EarlyStopped);
    assert_eq!(r.epochs, 4);
    assert_eq!(r.best_epoch, vec![0, 0, 0]);
    for k in 0..3 {
        assert_eq!(r.final_holdout_mse[k].to_bits(), r.holdout_mse[0][k].to_bits());
    }
    // The epoch cap and the observer's interrupt.
    let (_, r) = fit(&data, &small_config(3, 2, 2), &mut Silent).unwrap();
    assert_eq!((r.stop, r.epochs), (StopReason::MaxEpochs, 2));
    struct StopAt(usize);
    impl FitObserver for StopAt {
        fn on_step(&mut self, _: usize, _: usize) -> bool {
            self.0 -= 1;
            self.0 > 0
        }
    }
    let (_, r) = fit(&data, &small_config(3, 2, 50), &mut StopAt(3)).unwrap();
    assert_eq!((r.stop, r.steps, r.epochs), (StopReason::Interrupted, 3, 1));
}

#[test]
fn per_row_prediction_and_sampling() {
    let f = fitted();
    let m = &f.model;
    let n = 300;
    let t = SYS.sample(n, 6);
    let pred = m.predict(&t.observations, &t.actions, n).unwrap();
    let mut rng = Rng::new(1);
    let mut members = vec![0usize; n];
    m.random_elites(&mut rng, &mut members);
    assert!(members.iter().all(|k| m.elites().contains(k)));
    let mut mean = vec![0.0; n * 4];
    let mut lv = vec![0.0; n * 4];
    m.predict_per_row(&t.observations, &t.actions, &members, &mut mean, &mut lv).unwrap();
    for r in 0..n {
        let k = members[r];
        for j in 0..4 {
            let a = pred.member_mean(k)[r * 4 + j];
            assert!((mean[r * 4 + j] - a).abs() <= 1e-5 * (1.0 + a.abs()));
            let b = pred.member_logvar(k)[r * 4 + j];
            assert!((lv[r * 4 + j] - b).abs() <= 1e-5 * (1.0 + b.abs()));
        }
    }
    // Sampling: y = μ + σ·ε with ε drawn row by row (reward first) from the given RNG.
    let mut rew = vec![0.0; n];
    let mut next = vec![0.0; n * 3];
    pred.sample(&members, &mut Rng::new(42), &mut rew, &mut next).unwrap();
    let mut eps = Rng::new(42);
    for r in 0..n {
        let k = members[r];
        let (mu, v) =
            (&pred.member_mean(k)[r * 4..r * 4 + 4], &pred.member_logvar(k)[r * 4..r * 4 + 4]);
        assert_eq!(rew[r], mu[0] + (0.5 * v[0]).exp() * eps.normal());
        for j in 0..3 {
            assert_eq!(next[r * 3 + j], mu[1 + j] + (0.5 * v[1 + j]).exp() * eps.normal());
        }
    }
    // The sampled next states scatter around the truth with roughly the noise std.
    let mut err = 0.0f64;
    for r in 0..n {
        let (truth, _) = SYS.mean(t.observation(r), t.action(r));
        err += ((next[r * 3 + 2] - truth[2]) as f64).powi(2) / n as f64;
    }
    assert!((err.sqrt() / SYS.sigma_s[2] as f64 - 1.0).abs() < 0.25, "{}", err.sqrt());
    // The penalty over elites through the model equals the explicit-member version.
    let mut u1 = vec![0.0; n];
    let mut u2 = vec![0.0; n];
    let p = Penalty::MaxStdNorm { members: MemberSet::Elites };
    m.penalty(&pred, p, &mut u1).unwrap();
    penalty_of(&pred, p, m.elites(), &mut u2).unwrap();
    assert_eq!(u1, u2);
}

/// The elites-only prediction (a rollout whose samples and penalty use the elites): the listed
/// members' outputs, samples and penalty are bitwise those of the all-member prediction; the
/// other members are marked not computed, and sampling from or penalising over them is an
/// error, never a silent NaN.
#[test]
fn elites_only_prediction_equals_the_full_one_on_the_elites() {
    let f = fitted();
    let m = &f.model;
    let n = 1000;
    let t = SYS.sample(n, 9);
    let full = m.predict(&t.observations, &t.actions, n).unwrap();
    let mut part = maple_dynamics::Prediction::default();
    m.predict_members_into(&t.observations, &t.actions, n, m.elites(), &mut part).unwrap();
    for k in 0..m.members() {
        if m.elites().contains(&k) {
            assert_eq!(bits(part.member_mean(k)), bits(full.member_mean(k)), "member {k}");
            assert_eq!(bits(part.member_logvar(k)), bits(full.member_logvar(k)), "member {k}");
        } else {
            assert!(!part.computed[k] && part.member_mean(k).iter().all(|x| x.is_nan()));
        }
    }
    let mut members = vec![0usize; n];
    m.random_elites(&mut Rng::new(3), &mut members);
    let sample = |p: &maple_dynamics::Prediction, members: &[usize]| {
        let (mut rew, mut next) = (vec![0.0; n], vec![0.0; n * 3]);
        p.sample(members, &mut Rng::new(5), &mut rew, &mut next).map(|()| (rew, next))
    };
    assert_eq!(sample(&part, &members).unwrap(), sample(&full, &members).unwrap());
    let elites = Penalty::MaxStdNorm { members: MemberSet::Elites };
    let (mut u1, mut u2) = (vec![0.0; n], vec![0.0; n]);
    m.penalty(&full, elites, &mut u1).unwrap();
    m.penalty(&part, elites, &mut u2).unwrap();
    assert_eq!(bits(&u1), bits(&u2));
    let outsider = (0..m.members()).find(|k| !m.elites().contains(k)).unwrap();
    let e = sample(&part, &vec![outsider; n]).unwrap_err();
    assert!(e.to_string().contains("not computed"), "{e}");
    let all = Penalty::MaxStdNorm { members: MemberSet::All };
    assert!(m.penalty(&part, all, &mut u2).is_err());
    assert!(m.predict_members_into(&t.observations, &t.actions, n, &[99], &mut part).is_err());
}
