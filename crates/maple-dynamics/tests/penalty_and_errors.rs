//! Hand-computed penalties, and every bad-input case as a clear, typed error.
#![allow(clippy::needless_range_loop)] // index loops mirror the formulas

mod common;

use common::{SYS, small_config, temp_dir};
use maple_dynamics::{
    DynamicsConfig, DynamicsError, ENSEMBLE_FILE, MemberSet, Penalty, Prediction, REPORT_FILE,
    Silent, TrainingData, fit, fit_or_load, penalty_of,
};

/// 3 members, 1 row, outputs [r, s0, s1].
fn hand_prediction() -> Prediction {
    let ln = |v: &[f32]| v.iter().map(|x| x.ln()).collect::<Vec<f32>>();
    let mut logvar = ln(&[1.0, 4.0, 4.0]); // ‖σ‖ = 3
    logvar.extend(ln(&[0.25, 0.25, 0.5])); // ‖σ‖ = 1
    logvar.extend(ln(&[4.0, 4.0, 8.0])); // ‖σ‖ = 4
    Prediction {
        members: 3,
        rows: 1,
        out_dim: 3,
        inputs: Vec::new(),
        // State means (1, 2), (3, 2), (2, 5); the reward column must not matter.
        mean: vec![10.0, 1.0, 2.0, -7.0, 3.0, 2.0, 0.5, 2.0, 5.0],
        logvar,
        computed: Vec::new(),
    }
}

fn pen(p: Penalty, members: &[usize]) -> f32 {
    let mut u = [0.0f32];
    penalty_of(&hand_prediction(), p, members, &mut u).unwrap();
    u[0]
}

#[test]
fn penalties_match_hand_computed_values() {
    let any = MemberSet::All; // the member list is explicit here
    let close = |a: f32, b: f32| assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    // max_k ‖σ_k‖₂ over all three: max(3, 1, 4) = 4; over {0, 1}: 3.
    close(pen(Penalty::MaxStdNorm { members: any }, &[0, 1, 2]), 4.0);
    close(pen(Penalty::MaxStdNorm { members: any }, &[0, 1]), 3.0);
    // Disagreement: mean (2, 3); deviations (−1, −1), (1, −1), (0, 2) → max norm 2.
    close(pen(Penalty::Disagreement { members: any }, &[0, 1, 2]), 2.0);
    // Over {0, 1}: mean (2, 2); deviations (∓1, 0) → 1.
    close(pen(Penalty::Disagreement { members: any }, &[0, 1]), 1.0);
    // Ensemble std: per-dim population variances 2/3 and 2 → ‖std‖ = √(8/3).
    close(pen(Penalty::EnsembleStd { members: any }, &[0, 1, 2]), (8.0f32 / 3.0).sqrt());
    close(pen(Penalty::EnsembleStd { members: any }, &[0, 1]), 1.0);
    // A single member has no disagreement.
    close(pen(Penalty::Disagreement { members: any }, &[2]), 0.0);
    assert_eq!(Penalty::default(), Penalty::MaxStdNorm { members: MemberSet::All });
    // Bad member lists are errors.
    let mut u = [0.0f32];
    assert!(penalty_of(&hand_prediction(), Penalty::default(), &[], &mut u).is_err());
    assert!(penalty_of(&hand_prediction(), Penalty::default(), &[3], &mut u).is_err());
    assert!(penalty_of(&hand_prediction(), Penalty::default(), &[0], &mut [0.0; 2]).is_err());
}

#[test]
fn nonfinite_rows_are_counted_and_can_be_dropped() {
    let mut t = SYS.sample(2000, 1);
    t.observations[5 * 3 + 1] = f32::NAN;
    t.actions[9 * 2] = f32::INFINITY;
    t.rewards[9] = f32::NAN; // same row as the action: counted once in `rows`
    t.next_observations[100 * 3] = f32::NEG_INFINITY;
    let err = TrainingData::from_transitions(&t, false).unwrap_err();
    match &err {
        DynamicsError::NonFinite {
            rows,
            total,
            observations,
            actions,
            rewards,
            next_observations,
            first_row,
        } => {
            assert_eq!((*rows, *total), (3, 2000));
            assert_eq!((*observations, *actions, *rewards, *next_observations), (1, 1, 1, 1));
            assert_eq!(*first_row, 5);
        }
        e => panic!("{e}"),
    }
    assert!(err.to_string().contains("--drop-nonfinite"), "{err}");
    let d = TrainingData::from_transitions(&t, true).unwrap();
    assert_eq!((d.len(), d.dropped_nonfinite), (1997, 3));
    assert!(!d.source.contains(&5) && !d.source.contains(&9) && !d.source.contains(&100));
    assert!(d.inputs.iter().chain(&d.targets).all(|x| x.is_finite()));
    // Through fit_or_load, the config's drop_nonfinite decides.
    let dir = temp_dir("nonfinite");
    let cfg = small_config(2, 1, 1);
    assert!(matches!(
        fit_or_load(&dir, &t, "x", &cfg, &mut Silent),
        Err(DynamicsError::NonFinite { rows: 3, .. })
    ));
    assert!(!dir.join(ENSEMBLE_FILE).exists());
    let out =
        fit_or_load(&dir, &t, "x", &DynamicsConfig { drop_nonfinite: true, ..cfg }, &mut Silent)
            .unwrap();
    assert_eq!(out.report.unwrap().dropped_nonfinite, 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dataset_smaller_than_the_holdout_is_an_error() {
    let t = SYS.sample(40, 1);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = DynamicsConfig { holdout_rows: Some(40), ..small_config(2, 1, 1) };
    let err = fit(&data, &cfg, &mut Silent).unwrap_err();
    assert!(matches!(err, DynamicsError::TooSmall { rows: 40, holdout: 40, .. }), "{err}");
    assert!(err.to_string().contains("--holdout"));
    // Too few rows for the fractional rule to hold anything out.
    let t = SYS.sample(4, 1);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    assert!(matches!(
        fit(&data, &small_config(2, 1, 1), &mut Silent),
        Err(DynamicsError::TooSmall { .. })
    ));
    // An invalid config is refused before any computation.
    let bad = DynamicsConfig { elites: 3, ..small_config(2, 1, 1) };
    assert!(matches!(
        fit(&data, &bad, &mut Silent),
        Err(DynamicsError::Config { field: "elites", .. })
    ));
}

#[test]
fn mismatched_dims_are_errors() {
    let mut t = SYS.sample(100, 1);
    t.actions.pop();
    let err = TrainingData::from_transitions(&t, false).unwrap_err();
    assert!(matches!(&err, DynamicsError::Shape { what, .. } if what == "actions"), "{err}");
    let mut t = SYS.sample(100, 1);
    t.next_observations.truncate(50);
    assert!(matches!(
        TrainingData::from_transitions(&t, false),
        Err(DynamicsError::Shape { what, .. }) if what == "next_observations"
    ));
    // Predicting with the wrong widths.
    let t = SYS.sample(500, 1);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let (m, _) = fit(&data, &small_config(2, 1, 1), &mut Silent).unwrap();
    assert!(m.predict(&t.observations[..9], &t.actions[..6], 3).is_ok());
    let err = m.predict(&t.observations[..8], &t.actions[..6], 3).unwrap_err();
    assert!(err.to_string().contains("observations"), "{err}");
    assert!(m.predict(&t.observations[..9], &t.actions[..7], 3).is_err());
    let mut mean = vec![0.0; 8];
    let mut lv = vec![0.0; 8];
    assert!(
        m.predict_per_row(&t.observations[..6], &t.actions[..4], &[0, 2], &mut mean, &mut lv)
            .is_err()
    );
    // A saved ensemble is not reused for data of other dims: fit_or_load refits.
    let dir = temp_dir("dims");
    let cfg = small_config(2, 1, 1);
    let first = fit_or_load(&dir, &t, "same-label", &cfg, &mut Silent).unwrap();
    assert!(!first.loaded);
    let mut wide = SYS.sample(500, 1);
    wide.obs_dim = 1;
    wide.act_dim = 5; // same number of values, other split
    wide.observations = t.observations.iter().step_by(3).copied().collect();
    wide.next_observations = t.next_observations.iter().step_by(3).copied().collect();
    wide.actions = (0..500 * 5).map(|i| i as f32 * 1e-3).collect();
    let second = fit_or_load(&dir, &wide, "same-label", &cfg, &mut Silent).unwrap();
    assert!(!second.loaded);
    assert_eq!(second.ensemble.obs_dim(), 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn divergence_is_an_error_and_leaves_no_checkpoint() {
    // Finite but enormous targets: (μ − y)² overflows f32 on the first step.
    let mut t = SYS.sample(600, 1);
    t.rewards.iter_mut().for_each(|r| *r *= 1e30);
    let dir = temp_dir("diverge");
    let err = fit_or_load(&dir, &t, "x", &small_config(2, 1, 3), &mut Silent).unwrap_err();
    match &err {
        DynamicsError::Diverged { epoch: 0, step: 0, .. } => {}
        e => panic!("{e}"),
    }
    assert!(err.to_string().contains("no checkpoint was written"));
    assert!(!dir.join(ENSEMBLE_FILE).exists());
    assert!(!dir.join(REPORT_FILE).exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fit_or_load_reuses_a_matching_ensemble_and_refits_otherwise() {
    let t = SYS.sample(900, 1);
    let dir = temp_dir("reuse");
    let cfg = small_config(3, 2, 2);
    let a = fit_or_load(&dir, &t, "data.hdf5", &cfg, &mut Silent).unwrap();
    assert!(!a.loaded && a.not_reused.is_none());
    assert!(dir.join(ENSEMBLE_FILE).exists() && dir.join(REPORT_FILE).exists());
    // Same data, same config: loaded, no step taken.
    struct NoSteps;
    impl maple_dynamics::FitObserver for NoSteps {
        fn on_step(&mut self, _: usize, _: usize) -> bool {
            panic!("refitted instead of loading")
        }
    }
    let b = fit_or_load(&dir, &t, "data.hdf5", &cfg, &mut NoSteps).unwrap();
    assert!(b.loaded);
    assert_eq!(b.fingerprint, a.fingerprint);
    assert_eq!(b.report.as_ref().unwrap().elites, a.report.as_ref().unwrap().elites);
    assert_eq!(b.ensemble, a.ensemble);
    // Another config: refit.
    let c =
        fit_or_load(&dir, &t, "data.hdf5", &DynamicsConfig { seed: 1, ..cfg.clone() }, &mut Silent)
            .unwrap();
    assert!(!c.loaded);
    assert_eq!(c.not_reused.as_deref(), Some("config differs"));
    // Other data (one value changed): refit.
    let mut t2 = t.clone();
    t2.rewards[450] += 1.0;
    let d = fit_or_load(
        &dir,
        &t2,
        "data.hdf5",
        &DynamicsConfig { seed: 1, ..cfg.clone() },
        &mut Silent,
    )
    .unwrap();
    assert!(!d.loaded);
    assert!(d.not_reused.unwrap().contains("fingerprint"));
    // A corrupt file is reported and replaced.
    std::fs::write(dir.join(ENSEMBLE_FILE), b"not a checkpoint").unwrap();
    let e = fit_or_load(&dir, &t, "data.hdf5", &cfg, &mut Silent).unwrap();
    assert!(!e.loaded && e.not_reused.unwrap().starts_with("unreadable"));
    assert!(fit_or_load(&dir, &t, "data.hdf5", &cfg, &mut Silent).unwrap().loaded);
    std::fs::remove_dir_all(&dir).unwrap();
}
