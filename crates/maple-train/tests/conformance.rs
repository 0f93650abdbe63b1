//! The conformance harness of the run driver: every algorithm ([`Algo::ALL`]: MAPLE, its
//! ablations and baselines, the VariBAD pair, and the comparison suite TD3+BC, IQL, CQL,
//! COMBO, MOBILE) on a tiny synthetic Hopper-shaped dataset with a tiny fitted ensemble and an
//! evaluation of one short episode in the Hopper-shaped drift probe, whose dynamics are the
//! dataset's (`maple_env::probe::Drift`: no simulator, so the harness runs without the feature
//! `mujoco`; one test evaluates in MuJoCo's Hopper where the build has it):
//! - output shapes (metrics.csv columns and rows, rollout rows, actions), finite metrics, the
//!   run directory (config.toml `algo`, meta.json, checkpoints);
//! - the inference checkpoint and the resume state reproduce the trained agent's actions;
//! - two runs with one seed are identical (except wall times);
//! - resume: 4 epochs straight == 2 epochs, stop, resume to 4 (metrics.csv except `time/*`,
//!   final parameters bitwise);
//! - the divergence guard: an injected NaN stops the run naming the epoch and the metric,
//!   meta.json says `diverged`, and the checkpoints on disk are the last good ones.

use std::path::{Path, PathBuf};

use maple_agents::context_sac::{ContextSac, VaeConfig};
use maple_agents::iql::Iql;
use maple_agents::sac::Sac;
use maple_agents::td3bc::Td3Bc;
use maple_core::Rng;
use maple_data::{SegmentOptions, Trajectories, Transitions, segment};
use maple_dynamics::{DynamicsConfig, Ensemble, Silent, TrainingData, fit};
use maple_env::Task;
use maple_nn::Checkpoint;
use maple_train::RunError;
use maple_train::algos::{self, RunInputs};
use maple_train::config::{
    AgentKind, Algo, DatasetKind, RunConfig, baseline_config, mopo_config,
    without_maple_constraints,
};
use maple_train::env::EnvConfig;
use maple_train::run::{
    Control, EpochMetrics, METRIC_COLUMNS, Observer, Quiet, RunOptions, RunOutcome, Status,
};

const S: usize = 11;
const A: usize = 3;

/// 12 trajectories of 25 steps: a standing hopper drifting slowly, `s' = 0.95·s + 0.05·pad(a)`
/// around the posture `(1.25, 0)`, reward `1 + 0.1·s[5]`; consecutive rows chain exactly, so
/// the segmentation finds the 12 trajectories.
fn data() -> Trajectories {
    let mut rng = Rng::new(7);
    let (mut obs, mut act, mut next, mut rew) = (vec![], vec![], vec![], vec![]);
    let mut terminals = vec![];
    for _ in 0..12 {
        let mut s: Vec<f32> = (0..S).map(|_| 0.05 * rng.normal()).collect();
        s[0] += 1.25;
        for t in 0..25 {
            let a: Vec<f32> = (0..A).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let mut n = s.clone();
            for j in 0..S {
                let base = if j == 0 { 1.25 } else { 0.0 };
                n[j] = base + 0.95 * (s[j] - base) + 0.05 * a[j % A];
            }
            obs.extend_from_slice(&s);
            act.extend_from_slice(&a);
            next.extend_from_slice(&n);
            rew.push(1.0 + 0.1 * s[5]);
            terminals.push(t == 24 && rng.below(2) == 0);
            s = n;
        }
    }
    let n = rew.len();
    let t = Transitions {
        obs_dim: S,
        act_dim: A,
        observations: obs,
        actions: act,
        next_observations: next,
        rewards: rew,
        terminals,
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    segment(t, SegmentOptions::reference())
}

fn ensemble(traj: &Trajectories) -> Ensemble {
    let dcfg = DynamicsConfig {
        members: 3,
        elites: 2,
        hidden_units: 8,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        max_epochs: Some(3),
        seed: 3,
        ..DynamicsConfig::default()
    };
    let td = TrainingData::from_transitions(&traj.transitions, false).unwrap();
    fit(&td, &dcfg, &mut Silent).unwrap().0
}

fn tiny(algo: Algo, epochs: usize) -> RunConfig {
    let mut base = RunConfig::paper();
    let s = &mut base.schedule;
    (s.epochs, s.updates_per_epoch, s.eval_episodes, s.eval_max_steps) = (epochs, 6, 1, 15);
    (s.checkpoint_every, s.seed) = (1, 11);
    let m = &mut base.model;
    (m.rollout_batch, m.model_pool_rows, m.horizon) = (40, 400, 4);
    (base.context.rnn_hidden, base.context.refresh_every) = (8, 2);
    (base.sac.mlp_hidden, base.sac.batch_rows) = (vec![16], 16);
    if algo.varibad() {
        base.context.vae = Some(VaeConfig { decoder_hidden: vec![8], ..VaeConfig::default() });
    }
    match algo {
        Algo::Mopo => mopo_config(&base, Task::Hopper, DatasetKind::Medium),
        // H = 1000 over ⌈40·4/1000⌉ = 1 rollout per epoch, 20 windows of 50 in a 32-window pool.
        Algo::Varibad => without_maple_constraints(base),
        // The suite's own tables; the networks stay tiny and CQL's term samples 3 actions.
        Algo::Td3Bc | Algo::Iql | Algo::Cql | Algo::Combo | Algo::Mobile => {
            let mut c = baseline_config(algo, &base, Task::Hopper, Some(DatasetKind::Medium));
            c.sac.mlp_hidden = vec![16];
            if let Some(q) = c.baselines.cql.as_mut() {
                q.samples = 3;
            }
            if let Some(m) = c.baselines.mobile.as_mut() {
                m.samples = 3;
            }
            c
        }
        _ => base,
    }
}

/// `cfg` with one edit.
fn with(cfg: &RunConfig, edit: impl FnOnce(&mut RunConfig)) -> RunConfig {
    let mut c = cfg.clone();
    edit(&mut c);
    c
}

struct Fixture {
    traj: Trajectories,
    ensemble: Ensemble,
    env: EnvConfig,
}

impl Fixture {
    fn new() -> Self {
        let traj = data();
        let ensemble = ensemble(&traj);
        Fixture { traj, ensemble, env: EnvConfig::drift_like(Task::Hopper) }
    }

    fn inputs(&self, algo: Algo) -> RunInputs<'_> {
        RunInputs {
            task: Task::Hopper,
            traj: &self.traj,
            ensemble: algo.uses_model().then_some(&self.ensemble),
            env: &self.env,
            dataset: "synthetic-hopper-medium",
            dynamics: None,
            mopo_kind: (algo == Algo::Mopo).then_some(DatasetKind::Medium),
        }
    }

    fn run(
        &self,
        algo: Algo,
        cfg: &RunConfig,
        dir: &Path,
        obs: &mut dyn Observer,
        opts: &RunOptions,
    ) -> Result<RunOutcome, RunError> {
        algos::train(algo, cfg, &self.inputs(algo), dir, obs, opts)
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-conformance-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// metrics.csv without the `time/*` columns.
fn without_time(csv: &str) -> Vec<String> {
    let keep: Vec<bool> =
        csv.lines().next().unwrap().split(',').map(|c| !c.starts_with("time/")).collect();
    csv.lines()
        .map(|l| {
            l.split(',').zip(&keep).filter(|x| *x.1).map(|x| x.0).collect::<Vec<_>>().join(",")
        })
        .collect()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn same_params(a: &Checkpoint, b: &Checkpoint) -> bool {
    a.tensors.len() == b.tensors.len()
        && a.tensors.iter().zip(&b.tensors).all(|((ka, (sa, va)), (kb, (sb, vb)))| {
            ka == kb && sa == sb && va.iter().zip(vb).all(|(x, y)| x.to_bits() == y.to_bits())
        })
}

/// Deterministic actions of an agent loaded from `path` (inference checkpoint or state).
fn actions(algo: Algo, path: &Path, state: bool, obs: &[f32], n: usize) -> Vec<f32> {
    use maple_agents::MemorylessPolicy;
    let mut noise = Rng::new(0);
    let plain: Box<dyn MemorylessPolicy> = match algo.agent() {
        AgentKind::Context => {
            let a =
                if state { ContextSac::load_state(path) } else { ContextSac::load(path) }.unwrap();
            let last = vec![0.0; n * A];
            let hid = a.initial_hidden(n);
            return a.act(obs, &last, &vec![0.0; n], &hid, n, true, &mut noise).0;
        }
        AgentKind::Sac => {
            Box::new(if state { Sac::load_state(path) } else { Sac::load(path) }.unwrap())
        }
        AgentKind::Td3Bc => {
            Box::new(if state { Td3Bc::load_state(path) } else { Td3Bc::load(path) }.unwrap())
        }
        AgentKind::Iql => {
            Box::new(if state { Iql::load_state(path) } else { Iql::load(path) }.unwrap())
        }
    };
    plain.act(obs, n, true, &mut noise)
}

/// The parameters of the inference checkpoint at `path`, loaded as `algo`'s agent.
fn loaded_params(algo: Algo, path: &Path) -> Checkpoint {
    match algo.agent() {
        AgentKind::Context => ContextSac::load(path).unwrap().checkpoint(),
        AgentKind::Sac => Sac::load(path).unwrap().checkpoint(),
        AgentKind::Td3Bc => Td3Bc::load(path).unwrap().checkpoint(),
        AgentKind::Iql => Iql::load(path).unwrap().checkpoint(),
    }
}

struct StopAfter(usize);
impl Observer for StopAfter {
    fn on_epoch(&mut self, m: &EpochMetrics, _epochs: usize) -> Control {
        if m.epoch + 1 == self.0 { Control::Stop } else { Control::Continue }
    }
}

#[test]
fn every_algorithm_shapes_finite_metrics_checkpoints_and_determinism() {
    let fx = Fixture::new();
    let probe: Vec<f32> = fx.traj.transitions.observations[..5 * S].to_vec();
    for algo in Algo::ALL {
        let cfg = tiny(algo, 2);
        let dir = tmp(&format!("shape-{}", algo.name()));
        let o = fx.run(algo, &cfg, &dir, &mut Quiet, &RunOptions::default()).unwrap();
        assert_eq!((o.status, o.epochs_done, o.epochs.len()), (Status::Finished, 2, 2));
        // metrics.csv: the stable header, one row per epoch, every field a number.
        let csv = read(&dir.join("metrics.csv"));
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], METRIC_COLUMNS.join(","), "{}", algo.name());
        assert_eq!(lines.len(), 3);
        for l in &lines[1..] {
            assert_eq!(l.split(',').count(), METRIC_COLUMNS.len());
            assert!(l.split(',').all(|x| x.parse::<f64>().is_ok()), "{l}");
        }
        for m in &o.epochs {
            for (name, v) in m.train.named() {
                assert!(v.is_finite(), "{}: {name} = {v}", algo.name());
            }
            assert_eq!(m.train.target_q_mean.is_some(), algo.context_agent());
            assert_eq!(m.train.vae.is_some(), algo.varibad());
            // Each comparison algorithm reports its own terms, and only those.
            let present: Vec<&str> = m
                .train
                .terms
                .columns()
                .iter()
                .filter(|(_, t)| t.value().is_some())
                .map(|(c, _)| *c)
                .collect();
            let expected: &[&str] = match algo {
                Algo::Cql | Algo::Combo => &["train/cql_gap"],
                Algo::Td3Bc => &["train/bc_lambda", "train/bc_loss"],
                Algo::Iql => &["train/value_loss", "train/v_mean", "train/adv_weight_mean"],
                Algo::Mobile => &["train/bellman_penalty"],
                _ => &[],
            };
            assert_eq!(present, expected, "{}", algo.name());
            assert!(m.eval_return_mean.is_finite() && m.eval_normalized_score.is_finite());
            assert!(m.eval_length_mean >= 1.0 && m.eval_length_mean <= 15.0);
            let rows = if algo.uses_model() { cfg.model.rollout_batch } else { 0 };
            assert_eq!(m.rollout.rows, rows, "{}", algo.name());
            assert!(m.rollout.valid_steps <= rows * cfg.model.horizon);
            assert_eq!(m.updates, 6 * (m.epoch as u64 + 1));
        }
        assert_eq!(o.epochs[0].refreshed, algo.context_agent());
        assert!(!o.epochs[1].refreshed);
        let m1 = &o.epochs[1];
        match algo {
            _ if algo.context_agent() => {
                assert_eq!(m1.model_pool_rows, 2 * cfg.model.rollout_batch)
            }
            _ if !algo.uses_model() => assert_eq!(m1.model_pool_rows, 0),
            _ => assert!(m1.model_pool_rows > 0 && m1.model_pool_rows <= 80 * cfg.model.horizon),
        }
        // The run directory.
        let toml = read(&dir.join("config.toml"));
        assert!(toml.starts_with(&format!("algo = \"{}\"\ntask = \"hopper\"\n", algo.name())));
        assert_eq!(toml.contains("[rollout]"), algo.uses_model());
        let meta: serde_json::Value = serde_json::from_str(&read(&dir.join("meta.json"))).unwrap();
        assert_eq!(meta["status"], "finished");
        assert_eq!(meta["algo"], algo.name());
        assert_eq!((meta["epochs_done"].as_u64(), meta["seed"].as_u64()), (Some(2), Some(11)));
        let ck = dir.join("checkpoints");
        assert!(ck.join("epoch-0001/progress.json").is_file());
        assert!(ck.join("epoch-0002/metrics.csv").is_file());
        // Save/load reproduces the trained agent: parameters and deterministic actions.
        let inference = ck.join("agent.safetensors");
        let state = ck.join("epoch-0002/agent_state.safetensors");
        let a1 = actions(algo, &inference, false, &probe, 5);
        let a2 = actions(algo, &state, true, &probe, 5);
        assert_eq!(a1.len(), 5 * A);
        assert!(a1.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
        assert_eq!(a1, a2, "{}", algo.name());
        let loaded = loaded_params(algo, &inference);
        assert!(same_params(&loaded, &o.final_params), "{}", algo.name());
        // One seed, one run.
        let again = tmp(&format!("shape-{}-again", algo.name()));
        let o2 = fx.run(algo, &cfg, &again, &mut Quiet, &RunOptions::default()).unwrap();
        assert_eq!(without_time(&read(&again.join("metrics.csv"))), without_time(&csv));
        assert!(same_params(&o2.final_params, &o.final_params), "{}", algo.name());
        // Another seed, another run.
        let other = tmp(&format!("shape-{}-other", algo.name()));
        let o3 = fx
            .run(
                algo,
                &with(&cfg, |c| c.schedule.seed = 12),
                &other,
                &mut Quiet,
                &RunOptions::default(),
            )
            .unwrap();
        assert!(!same_params(&o3.final_params, &o.final_params), "{}", algo.name());
        for d in [dir, again, other] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

/// CQL's Lagrange form reports its multiplier α′ beside the gap; the fixed form does not.
#[test]
fn the_lagrange_form_of_cql_reports_its_multiplier() {
    let fx = Fixture::new();
    let cfg = with(&tiny(Algo::Cql, 1), |c| c.baselines.cql.as_mut().unwrap().lagrange = true);
    let dir = tmp("cql-lagrange");
    let o = fx.run(Algo::Cql, &cfg, &dir, &mut Quiet, &RunOptions::default()).unwrap();
    let t = &o.epochs[0].train.terms;
    let alpha_prime = t.cql_alpha_prime.value().unwrap();
    assert!(alpha_prime > 0.0 && alpha_prime.is_finite(), "{alpha_prime}");
    assert!(t.cql_gap.value().unwrap().is_finite());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn resume_equals_an_uninterrupted_run_for_every_algorithm() {
    let fx = Fixture::new();
    for algo in Algo::ALL {
        let cfg = with(&tiny(algo, 4), |c| c.schedule.checkpoint_every = 3);
        let straight = tmp(&format!("straight-{}", algo.name()));
        let s = fx.run(algo, &cfg, &straight, &mut Quiet, &RunOptions::default()).unwrap();
        assert_eq!(s.status, Status::Finished);
        // Stop after 2 epochs (a checkpoint is written at the stop), then resume to 4.
        let cut = tmp(&format!("cut-{}", algo.name()));
        let first = fx.run(algo, &cfg, &cut, &mut StopAfter(2), &RunOptions::default()).unwrap();
        assert_eq!((first.status, first.epochs_done), (Status::Stopped, 2));
        let meta = read(&cut.join("meta.json"));
        assert!(meta.contains("\"status\": \"stopped\""), "{meta}");
        assert!(!cut.join("checkpoints/agent.safetensors").exists());
        let resume = RunOptions { resume: true, ..RunOptions::default() };
        let second = fx.run(algo, &cfg, &cut, &mut Quiet, &resume).unwrap();
        assert_eq!(
            (second.status, second.epochs_done, second.epochs.len()),
            (Status::Finished, 4, 2)
        );
        assert_eq!(second.epochs[0].epoch, 2);
        let a = read(&straight.join("metrics.csv"));
        let b = read(&cut.join("metrics.csv"));
        assert_eq!(b.lines().count(), 5);
        assert_eq!(without_time(&a), without_time(&b), "{}", algo.name());
        assert!(same_params(&s.final_params, &second.final_params), "{}", algo.name());
        let meta: serde_json::Value = serde_json::from_str(&read(&cut.join("meta.json"))).unwrap();
        assert_eq!(
            (meta["status"].as_str(), meta["resumes"].as_u64()),
            (Some("finished"), Some(1))
        );
        // The newest two checkpoints are kept: epochs 3 and 4 (2 went).
        let mut kept: Vec<String> = std::fs::read_dir(cut.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .filter(|n| n.starts_with("epoch-"))
            .collect();
        kept.sort();
        assert_eq!(kept, ["epoch-0003", "epoch-0004"], "{}", algo.name());
        // Resuming a finished run does nothing and keeps its final agent.
        let side = read(&cut.join("checkpoints/agent.json"));
        let again = fx.run(algo, &cfg, &cut, &mut Quiet, &resume).unwrap();
        assert_eq!((again.epochs.len(), again.epochs_done), (0, 4));
        assert_eq!(read(&cut.join("checkpoints/agent.json")), side);
        assert_eq!(without_time(&read(&cut.join("metrics.csv"))), without_time(&a));
        // A resume with other settings is refused before any training.
        let other = with(&cfg, |c| c.schedule.updates_per_epoch = 7);
        let e = fx.run(algo, &other, &cut, &mut Quiet, &resume).unwrap_err();
        assert!(matches!(e, RunError::ResumeMismatch { .. }), "{e}");
        for d in [straight, cut] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

#[test]
fn divergence_stops_with_the_epoch_and_metric_and_keeps_the_last_good_checkpoint() {
    let fx = Fixture::new();
    for algo in [Algo::Maple, Algo::SacOffline, Algo::VaribadMaple] {
        let cfg = tiny(algo, 4);
        // Reference: the same run stopped after 2 epochs.
        let good = tmp(&format!("good-{}", algo.name()));
        fx.run(algo, &cfg, &good, &mut StopAfter(2), &RunOptions::default()).unwrap();
        let bad = tmp(&format!("bad-{}", algo.name()));
        let opts = RunOptions { inject_nan_at_epoch: Some(2), ..RunOptions::default() };
        let e = fx.run(algo, &cfg, &bad, &mut Quiet, &opts).unwrap_err();
        match &e {
            RunError::Diverged { epoch, metric, value, .. } => {
                assert_eq!((*epoch, metric.as_str()), (2, "train/qf1_loss"));
                assert!(value.is_nan());
            }
            other => panic!("expected divergence, got {other}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("epoch 2") && msg.contains("train/qf1_loss"), "{msg}");
        let meta: serde_json::Value = serde_json::from_str(&read(&bad.join("meta.json"))).unwrap();
        assert_eq!(meta["status"], "diverged");
        assert!(meta["error"].as_str().unwrap().contains("train/qf1_loss"));
        assert_eq!(meta["last_checkpoint"], "checkpoints/epoch-0002");
        // Nothing was saved after the bad epoch; the last checkpoint is the good run's, byte
        // for byte.
        let ck = bad.join("checkpoints");
        assert!(!ck.join("epoch-0003").exists() && !ck.join("agent.safetensors").exists());
        let (b, g) = (ck.join("epoch-0002"), good.join("checkpoints/epoch-0002"));
        for f in ["agent_state.safetensors", "progress.json"] {
            let same = std::fs::read(b.join(f)).unwrap() == std::fs::read(g.join(f)).unwrap();
            assert!(same, "{}: epoch-0002/{f} differs", algo.name());
        }
        let (x, y) = (read(&b.join("metrics.csv")), read(&g.join("metrics.csv")));
        assert_eq!(without_time(&x), without_time(&y));
        // metrics.csv in the run directory holds the two good epochs only.
        assert_eq!(read(&bad.join("metrics.csv")).lines().count(), 3);
        // And the run resumes from it (the injection was a one-off).
        let resume = RunOptions { resume: true, ..RunOptions::default() };
        let o = fx.run(algo, &cfg, &bad, &mut Quiet, &resume).unwrap();
        assert_eq!((o.status, o.epochs_done), (Status::Finished, 4));
        for d in [good, bad] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

#[test]
fn a_huge_learning_rate_is_caught_by_the_guard() {
    // Adam at lr 1e9 moves every weight by about 1e9 per update: Q explodes or turns
    // non-finite in the first epoch, and the guard must name it.
    let fx = Fixture::new();
    let cfg = with(&tiny(Algo::SacOffline, 3), |c| {
        c.schedule.updates_per_epoch = 40;
        c.sac.lr = 1e9;
    });
    let dir = tmp("huge-lr");
    let r = fx.run(Algo::SacOffline, &cfg, &dir, &mut Quiet, &RunOptions::default());
    match r {
        Err(e @ RunError::Diverged { .. }) => {
            println!("{e}");
            let RunError::Diverged { metric, .. } = e else { unreachable!() };
            assert!(
                metric.starts_with("train/")
                    || metric.starts_with("eval/")
                    || metric.starts_with("parameter")
            );
        }
        other => panic!("expected divergence, got {:?}", other.map(|o| o.epochs_done)),
    }
    let meta = read(&dir.join("meta.json"));
    assert!(meta.contains("\"status\": \"diverged\""), "{meta}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn evaluation_follows_eval_every_and_always_ends_the_run() {
    let fx = Fixture::new();
    let cfg = with(&tiny(Algo::SacOffline, 3), |c| c.schedule.eval_every = 2);
    let dir = tmp("eval-every");
    let o = fx.run(Algo::SacOffline, &cfg, &dir, &mut Quiet, &RunOptions::default()).unwrap();
    let scored: Vec<bool> = o.epochs.iter().map(|m| m.eval_return_mean.is_finite()).collect();
    assert_eq!(scored, [false, true, true]);
    assert!(o.epochs[0].eval_normalized_score.is_nan());
    std::fs::remove_dir_all(dir).unwrap();
}

/// The evaluation environment is what config.toml records, and a run on the drift probe is
/// evaluated there (an episode of the probe pays about 1 a step for its 15 steps).
#[test]
fn the_probe_environment_is_recorded_and_scored() {
    let fx = Fixture::new();
    let dir = tmp("probe-env");
    let o = fx.run(Algo::Maple, &tiny(Algo::Maple, 1), &dir, &mut Quiet, &RunOptions::default());
    let m = &o.unwrap().epochs[0];
    assert_eq!(m.eval_length_mean, 15.0);
    assert!((m.eval_return_mean - 15.0).abs() < 3.0, "{}", m.eval_return_mean);
    let toml = read(&dir.join("config.toml"));
    assert!(toml.contains("[env]\nobs_dim = 11\nact_dim = 3\n"), "{toml}");
    let back = maple_train::run::ResolvedConfig::read(&dir).unwrap();
    assert_eq!(back.env, fx.env);
    // An environment of another shape is refused before anything runs.
    let cheetah = EnvConfig::drift_like(Task::HalfCheetah);
    let inputs = RunInputs { env: &cheetah, ..fx.inputs(Algo::Maple) };
    let e = algos::resolve(Algo::Maple, &tiny(Algo::Maple, 1), &inputs).unwrap_err();
    assert!(matches!(e, RunError::EnvMismatch { .. }), "{e}");
    assert!(e.to_string().contains("drift(17, 6)") && e.to_string().contains("hopper"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Where the build has MuJoCo, the same driver evaluates in the simulated Hopper.
#[cfg(feature = "mujoco")]
#[test]
fn mujoco_evaluation_runs_in_the_driver() {
    let fx = Fixture { env: EnvConfig::mujoco(Task::Hopper), ..Fixture::new() };
    let dir = tmp("mujoco-env");
    for algo in [Algo::Maple, Algo::Mopo] {
        let o = fx.run(algo, &tiny(algo, 1), &dir, &mut Quiet, &RunOptions::default()).unwrap();
        let m = &o.epochs[0];
        assert!(m.eval_return_mean.is_finite() && (1.0..=15.0).contains(&m.eval_length_mean));
        let toml = read(&dir.join("config.toml"));
        assert!(toml.contains("[env]\ntask = \"hopper\"\nversion = \"v4\""), "{toml}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// Without MuJoCo, a run that names it fails at once with the reason, and one without
/// evaluation trains.
#[cfg(not(feature = "mujoco"))]
#[test]
fn without_mujoco_a_mujoco_evaluation_is_a_clear_error() {
    let fx = Fixture { env: EnvConfig::mujoco(Task::Hopper), ..Fixture::new() };
    let dir = tmp("no-mujoco");
    let e = fx.run(Algo::Maple, &tiny(Algo::Maple, 1), &dir, &mut Quiet, &RunOptions::default());
    let e = e.unwrap_err().to_string();
    assert!(e.contains("no MuJoCo") && e.contains("eval_episodes = 0"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = with(&tiny(Algo::Maple, 1), |c| c.schedule.eval_episodes = 0);
    let o = fx.run(Algo::Maple, &cfg, &dir, &mut Quiet, &RunOptions::default()).unwrap();
    assert_eq!(o.status, Status::Finished);
    std::fs::remove_dir_all(dir).unwrap();
}
