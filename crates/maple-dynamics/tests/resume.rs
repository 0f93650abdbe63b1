//! Resumable fits: a fit stopped after some epochs and resumed from its state folder ends
//! bitwise where the uninterrupted fit ends; states of other fits are refused; half-written
//! state folders are ignored; a straight fit's numbers are those of the code before resuming
//! existed.

mod common;

use std::path::Path;

use common::{SYS, bits, small_config, temp_dir};
use maple_dynamics::{
    DynamicsConfig, DynamicsError, Ensemble, FIT_STATE_DIR, FitObserver, FitReport, Silent,
    StopReason, TrainingData, fit, fit_or_load, fit_or_load_with, fit_resumable, testing,
};

fn data() -> TrainingData {
    TrainingData::from_transitions(&SYS.sample(900, 11), false).unwrap()
}

/// Stops after `stop_after` steps (never when `None`); records `on_resume`.
#[derive(Default)]
struct Obs {
    stop_after: Option<usize>,
    steps: usize,
    resumed: Option<usize>,
}
impl FitObserver for Obs {
    fn on_step(&mut self, _: usize, _: usize) -> bool {
        self.steps += 1;
        self.stop_after.is_none_or(|n| self.steps < n)
    }
    fn on_resume(&mut self, epochs_done: usize) {
        self.resumed = Some(epochs_done);
    }
}

/// Everything but wall times is bitwise equal.
fn assert_same(a: &(Ensemble, FitReport), b: &(Ensemble, FitReport)) {
    assert_eq!(bits(&testing::parameters(&a.0)), bits(&testing::parameters(&b.0)), "parameters");
    assert_eq!(a.0.elites(), b.0.elites(), "elites");
    let (ra, rb) = (&a.1, &b.1);
    let rows = |r: &FitReport| -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
        (
            r.train_loss.iter().map(|v| bits(v)).collect(),
            r.holdout_mse.iter().map(|v| bits(v)).collect(),
        )
    };
    assert_eq!(rows(ra), rows(rb), "per-epoch losses");
    assert_eq!(bits(&ra.final_holdout_mse), bits(&rb.final_holdout_mse));
    assert_eq!(
        (ra.elites.clone(), ra.epochs, ra.steps, ra.stop, ra.best_epoch.clone()),
        (rb.elites.clone(), rb.epochs, rb.steps, rb.stop, rb.best_epoch.clone())
    );
    assert_eq!(ra.holdout_indices, rb.holdout_indices);
    assert_eq!(ra.epoch_secs.len(), rb.epoch_secs.len());
    // Wall times differ; fit_or_load adds the dataset fingerprint.
    let strip = |r: &FitReport| FitReport {
        wall_secs: 0.0,
        epoch_secs: Vec::new(),
        fingerprint: None,
        ..r.clone()
    };
    assert_eq!(strip(ra), strip(rb));
}

fn state_epochs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn hash_fit(p: &[f32], r: &FitReport) -> u64 {
    let mut d = maple_core::tensor_file::Digest::new();
    d.update_f32(p);
    for v in r.train_loss.iter().chain(&r.holdout_mse).chain([&r.final_holdout_mse]) {
        d.update_f32(v);
    }
    for &e in r.elites.iter().chain(&r.best_epoch) {
        d.update_u64(e as u64);
    }
    d.update_u64(r.steps as u64);
    d.update_u64(r.epochs as u64);
    d.finish()
}

#[test]
#[ignore = "bit pattern captured on this machine's CPU (gemm picks kernels per CPU); run with \
            --include-ignored"]
fn a_straight_fit_gives_the_bits_of_the_code_before_resuming() {
    // Captured at bd91c53 (before fit_resumable existed) on an AMD EPYC.
    let (m, r) = fit(&data(), &small_config(3, 2, 5), &mut Silent).unwrap();
    assert_eq!(format!("{:016x}", hash_fit(&testing::parameters(&m), &r)), "534ebae415d5dac2");
}

#[test]
fn checkpointing_does_not_change_a_straight_fit() {
    let (d, cfg) = (data(), small_config(3, 2, 5));
    let dir = temp_dir("resume-straight");
    let straight = fit(&d, &cfg, &mut Silent).unwrap();
    for every in [1, 2] {
        let _ = std::fs::remove_dir_all(&dir);
        let ck = fit_resumable(&d, &cfg, &mut Silent, Some(&dir), every).unwrap();
        assert_same(&straight, &ck);
        // Only the newest state stays: after the last epoch (5), whatever `every`.
        assert_eq!(state_epochs(&dir), vec!["epoch-000005"]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_fit_stopped_after_epoch_2_resumes_to_the_bits_of_a_straight_fit() {
    let d = data();
    let cfg = small_config(3, 2, 5);
    let straight = fit(&d, &cfg, &mut Silent).unwrap();
    let steps_per_epoch = straight.1.steps / straight.1.epochs;
    let dir = temp_dir("resume-after-2");

    // (1) A max-epochs stop at 2, then the same folder with max 5.
    let first = fit_resumable(&d, &small_config(3, 2, 2), &mut Silent, Some(&dir), 1).unwrap();
    assert_eq!((first.1.stop, first.1.epochs), (StopReason::MaxEpochs, 2));
    assert_eq!(state_epochs(&dir), vec!["epoch-000002"]);
    let mut obs = Obs::default();
    let resumed = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!(obs.resumed, Some(2));
    assert_eq!(obs.steps, 3 * steps_per_epoch, "only epochs 3..5 ran");
    assert_same(&straight, &resumed);

    // (2) An interrupt in the middle of epoch 3: the partial epoch is not saved, the state of
    // epoch 2 is resumed.
    std::fs::remove_dir_all(&dir).unwrap();
    let mut stop = Obs { stop_after: Some(2 * steps_per_epoch + 2), ..Obs::default() };
    let cut = fit_resumable(&d, &cfg, &mut stop, Some(&dir), 1).unwrap();
    assert_eq!((cut.1.stop, cut.1.epochs), (StopReason::Interrupted, 3));
    assert_eq!(state_epochs(&dir), vec!["epoch-000002"]);
    let mut obs = Obs::default();
    let resumed = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!(obs.resumed, Some(2));
    assert_same(&straight, &resumed);

    // (3) States every 2 epochs, interrupted in epoch 4: resumes from epoch 2.
    std::fs::remove_dir_all(&dir).unwrap();
    let mut stop = Obs { stop_after: Some(3 * steps_per_epoch + 1), ..Obs::default() };
    fit_resumable(&d, &cfg, &mut stop, Some(&dir), 2).unwrap();
    assert_eq!(state_epochs(&dir), vec!["epoch-000002"]);
    let mut obs = Obs::default();
    let resumed = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 2).unwrap();
    assert_eq!(obs.resumed, Some(2));
    assert_same(&straight, &resumed);

    // (4) Called once more on the finished fit's state: nothing runs, same result.
    let mut obs = Obs::default();
    let again = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 2).unwrap();
    assert_eq!((obs.resumed, obs.steps), (Some(5), 0));
    assert_same(&straight, &again);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_early_stopped_fit_resumes_to_the_same_stop() {
    // Only epoch 0 improves; patience 2 stops after 4 epochs.
    let d = data();
    let cfg =
        DynamicsConfig { improvement_threshold: 0.9999, patience: 2, ..small_config(3, 2, 50) };
    let straight = fit(&d, &cfg, &mut Silent).unwrap();
    assert_eq!((straight.1.stop, straight.1.epochs), (StopReason::EarlyStopped, 4));
    let spe = straight.1.steps / 4;
    let dir = temp_dir("resume-early");
    let mut stop = Obs { stop_after: Some(2 * spe + 1), ..Obs::default() };
    fit_resumable(&d, &cfg, &mut stop, Some(&dir), 1).unwrap();
    let resumed = fit_resumable(&d, &cfg, &mut Obs::default(), Some(&dir), 1).unwrap();
    assert_same(&straight, &resumed);
    // The saved state is the early-stopped one: resuming it stops at once.
    let mut obs = Obs::default();
    let again = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!((obs.resumed, obs.steps), (Some(4), 0));
    assert_same(&straight, &again);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_state_of_another_config_or_data_is_refused_naming_what_differs() {
    let d = data();
    let dir = temp_dir("resume-refused");
    fit_resumable(&d, &small_config(3, 2, 2), &mut Silent, Some(&dir), 1).unwrap();
    let refused = |cfg: &DynamicsConfig, d: &TrainingData| -> String {
        match fit_resumable(d, cfg, &mut Silent, Some(&dir), 1) {
            Err(e @ DynamicsError::StateMismatch { .. }) => e.to_string(),
            other => panic!("expected StateMismatch, got {:?}", other.map(|r| r.1)),
        }
    };
    let other = DynamicsConfig { hidden_units: 32, ..small_config(3, 2, 5) };
    let msg = refused(&other, &d);
    assert!(msg.contains("config `hidden_units` is 48 in the state, 32 now"), "{msg}");
    let msg = refused(&DynamicsConfig { seed: 9, ..small_config(3, 2, 5) }, &d);
    assert!(msg.contains("`seed` is 7 in the state, 9 now") && !msg.contains("hidden"), "{msg}");
    let other_data = TrainingData::from_transitions(&SYS.sample(900, 12), false).unwrap();
    let msg = refused(&small_config(3, 2, 5), &other_data);
    assert!(msg.contains("training data differs") && !msg.contains("config `"), "{msg}");
    let msg = refused(&small_config(3, 2, 1), &d);
    assert!(msg.contains("2 epochs done, past max_epochs 1"), "{msg}");
    // The run caps are not part of the identity: a larger cap or a wall-time cap resumes.
    let cfg = DynamicsConfig { max_wall_secs: Some(1e6), ..small_config(3, 2, 3) };
    let mut obs = Obs::default();
    fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!(obs.resumed, Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_half_written_state_folder_is_ignored() {
    let d = data();
    let cfg = small_config(3, 2, 5);
    let straight = fit(&d, &cfg, &mut Silent).unwrap();
    let dir = temp_dir("resume-half");
    // Only a temporary folder (a save cut short before its rename): a fresh start.
    let tmp = dir.join(".tmp-epoch-000003");
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::write(tmp.join("state.json"), b"{\"version\": 1, \"epo").unwrap();
    std::fs::write(tmp.join("state.safetensors"), b"\x10\0\0\0\0\0\0\0{\"__meta").unwrap();
    let mut obs = Obs::default();
    let fresh = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!(obs.resumed, None);
    assert_same(&straight, &fresh);
    assert_eq!(state_epochs(&dir), vec!["epoch-000005"], "the stale temporary folder is gone");

    // A complete state of epoch 2 next to a half-written one of epoch 3: epoch 2 is resumed.
    std::fs::remove_dir_all(&dir).unwrap();
    fit_resumable(&d, &small_config(3, 2, 2), &mut Silent, Some(&dir), 1).unwrap();
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::write(tmp.join("state.json"), b"{").unwrap();
    let mut obs = Obs::default();
    let resumed = fit_resumable(&d, &cfg, &mut obs, Some(&dir), 1).unwrap();
    assert_eq!(obs.resumed, Some(2));
    assert_same(&straight, &resumed);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fit_or_load_resumes_from_its_state_folder_and_removes_it() {
    let t = SYS.sample(900, 11);
    let d = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = small_config(3, 2, 5);
    let straight = fit(&d, &cfg, &mut Silent).unwrap();
    let dir = temp_dir("resume-fit-or-load");
    let state = dir.join(FIT_STATE_DIR);
    // A fit of this data and config cut off after epoch 2 (its process ended).
    fit_resumable(&d, &small_config(3, 2, 2), &mut Silent, Some(&state), 1).unwrap();
    let mut obs = Obs::default();
    let out = fit_or_load(&dir, &t, "toy", &cfg, &mut obs).unwrap();
    assert_eq!(obs.resumed, Some(2));
    assert!(!out.loaded && !state.exists(), "the state is removed once the ensemble is saved");
    assert_same(&straight, &(out.ensemble, out.report.unwrap()));
    // With checkpointing off nothing is written.
    let dir2 = temp_dir("resume-fit-or-load-off");
    fit_or_load_with(&dir2, &t, "toy", &small_config(3, 2, 1), &mut Silent, 0).unwrap();
    assert!(!dir2.join(FIT_STATE_DIR).exists());
    for d in [dir, dir2] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// The checkpoint's cost at D4RL size: 20 members of 4 × 200, hopper widths (S = 11, A = 3),
/// 255,000 rows; one epoch with a state written after it. Prints the epoch time, the time from
/// the epoch's end to the fit's return (the save, plus restoring snapshots and choosing elites
/// on 1,000 holdout rows) and the state's size.
#[test]
#[ignore = "minutes of CPU; run with --ignored --nocapture to measure"]
fn checkpoint_cost_at_d4rl_size() {
    use std::time::Instant;
    struct Timer(Option<Instant>, f64);
    impl FitObserver for Timer {
        fn on_epoch(&mut self, log: &maple_dynamics::EpochLog) {
            self.0 = Some(Instant::now());
            self.1 = log.secs;
        }
    }
    let n = 255_000;
    let mut rng = maple_core::Rng::new(3);
    let (s, a) = (11, 3);
    let t = maple_data::Transitions {
        obs_dim: s,
        act_dim: a,
        observations: (0..n * s).map(|_| rng.normal()).collect(),
        actions: (0..n * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect(),
        next_observations: (0..n * s).map(|_| rng.normal()).collect(),
        rewards: (0..n).map(|_| rng.normal()).collect(),
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    let d = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = DynamicsConfig { members: 20, elites: 14, max_epochs: Some(1), ..Default::default() };
    let dir = temp_dir("resume-cost");
    for every in [0, 1] {
        let mut timer = Timer(None, 0.0);
        fit_resumable(&d, &cfg, &mut timer, Some(&dir), every).unwrap();
        let tail = timer.0.unwrap().elapsed().as_secs_f64();
        let bytes: u64 = std::fs::read_dir(dir.join("epoch-000001"))
            .map(|r| r.filter_map(|e| e.ok()).map(|e| e.metadata().unwrap().len()).sum())
            .unwrap_or(0);
        println!(
            "every {every}: epoch {:.2} s, epoch end to return {tail:.3} s ({:.2} % of the \
             epoch), state {bytes} bytes",
            timer.1,
            100.0 * tail / timer.1
        );
    }
    let t0 = Instant::now();
    let mut obs = Obs::default();
    let cfg1 = DynamicsConfig { max_epochs: Some(1), ..cfg };
    fit_resumable(&d, &cfg1, &mut obs, Some(&dir), 1).unwrap();
    println!("resume (load + nothing to run): {:.3} s", t0.elapsed().as_secs_f64());
    std::fs::remove_dir_all(&dir).unwrap();
}
