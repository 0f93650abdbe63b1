//! The `maple inspect` report: detection, counts, scores, NaN counts, JSON and text forms.

mod common;
use common::{fixture, obs};
use maple_data::*;

#[test]
fn report_on_a_d4rl_v2_file() {
    let r = inspect(fixture("hopper-medium-v2.hdf5")).unwrap();
    assert_eq!(r.format, Format::D4rlHdf5);
    assert_eq!(r.version.as_deref(), Some("v2"));
    assert_eq!(r.task, Some(Task::Hopper));
    assert_eq!((r.transitions, r.obs_dim, r.act_dim), (60, 11, 3));
    assert_eq!((r.terminals, r.timeouts, r.terminal_and_timeout), (2, 2, 1));
    assert_eq!(r.qlearning_transitions, 57);
    assert_eq!(r.next_obs_mismatches, Some(0));
    let e = &r.episodes;
    assert_eq!((e.count, e.terminated, e.truncated, e.unfinished), (4, 2, 1, 1));
    let len = e.length.as_ref().unwrap();
    assert_eq!((len.min, len.max), (5.0, 25.0));
    // Returns: rewards are i / 2, episodes 0..20, 20..45, 45..50, 50..60.
    let ret = |a: usize, b: usize| (a..b).map(|i| i as f64 / 2.0).sum::<f64>();
    let returns = r.returns.as_ref().unwrap();
    assert_eq!(returns.max, ret(20, 45));
    assert_eq!(returns.min, ret(0, 20));
    // Normalised over the three complete episodes with D4RL's hopper reference scores.
    let s = r.normalized_score.as_ref().unwrap();
    assert_eq!((s.ref_min, s.ref_max), (-20.272305, 3234.3));
    let mean = [ret(0, 20), ret(20, 45), ret(45, 50)].iter().sum::<f64>() / 3.0;
    let want = 100.0 * (mean + 20.272305) / (3234.3 + 20.272305);
    assert!((s.score.mean - want).abs() < 1e-9, "{} vs {want}", s.score.mean);
    assert!(r.non_finite.is_empty());
    assert_eq!(r.obs_min[3], obs(0, 3));
    assert_eq!(r.obs_max[3], obs(59, 3));
    assert!(r.arrays.iter().any(|a| a.key == "infos/qpos" && a.dtype == "float64"));
    assert!(r.bytes > 0);
}

#[test]
fn report_counts_nan_and_inf_and_handles_unknown_tasks() {
    let r = inspect(fixture("bad/nan_obs.hdf5")).unwrap();
    assert_eq!(r.non_finite, vec![NonFiniteCount { key: "observations".into(), nan: 1, inf: 0 }]);
    assert!(r.task.is_none() && r.normalized_score.is_none());
    let r = inspect(fixture("bad/inf_reward.hdf5")).unwrap();
    assert_eq!(r.non_finite, vec![NonFiniteCount { key: "rewards".into(), nan: 0, inf: 1 }]);
}

#[test]
fn report_on_v0_minari_and_npz() {
    let r = inspect(fixture("walker2d_medium.hdf5")).unwrap();
    assert_eq!(r.timeouts_origin, TimeoutOrigin::Counted { max_episode_steps: 1000 });
    assert_eq!(r.next_observations, NextObsOrigin::Absent);
    assert_eq!(r.next_obs_mismatches, None);
    assert_eq!(r.task, Some(Task::Walker2d));
    let r = inspect(fixture("minari/pointy/toy-v0")).unwrap();
    assert_eq!(r.format, Format::Minari);
    assert_eq!(r.episodes.count, 12);
    // Minari's own reference scores (0 .. 100) are used.
    let s = r.normalized_score.unwrap();
    assert_eq!((s.ref_min, s.ref_max), (0.0, 100.0));
    let r = inspect(fixture("hopper-random-v2.npz")).unwrap();
    assert_eq!(r.format, Format::Npz);
    assert_eq!(r.task, Some(Task::Hopper));
}

#[test]
fn report_serialises_to_json_and_prints() {
    let r = inspect(fixture("hopper-medium-v2.hdf5")).unwrap();
    let json = serde_json::to_string_pretty(&r).unwrap();
    // serde_json's default float parsing may differ in the last bit, so compare the exact parts.
    let back: InspectReport = serde_json::from_str(&json).unwrap();
    assert_eq!(
        (&back.arrays, &back.episodes.count, &back.obs_max),
        (&r.arrays, &r.episodes.count, &r.obs_max)
    );
    assert!((back.normalized_score.unwrap().score.mean - 6.896112626591858).abs() < 1e-12);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["format"], "d4rl_hdf5");
    assert_eq!(v["episodes"]["terminated"], 2);
    let text = r.to_string();
    for needle in [
        "D4RL HDF5 (v2)",
        "hopper",
        "60 (obs dim 11, action dim 3)",
        "2 terminal",
        "normalised score",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
}

/// A file whose name names no task still gets its task (and score) from the `metadata/env`
/// that `maple collect` writes, e.g. `<stem>.policies/medium-replay.hdf5`.
#[test]
fn task_from_the_collectors_env_metadata() {
    let ds = read_d4rl(fixture("hopper-medium-v2.hdf5"), &ReadOptions::default()).unwrap();
    let mut cols = ds.into_columns();
    cols.metadata.retain(|m| m.key != "env" && m.key != "env_name");
    cols.metadata.push(MetaEntry { key: "env".into(), value: MetaValue::Text("Hopper-v4".into()) });
    let dir = common::temp_dir("inspect-env-meta");
    let path = dir.join("medium-replay.hdf5");
    let ds =
        Dataset::from_columns(cols, Provenance::in_memory(Some("medium-replay".into()))).unwrap();
    write_d4rl(&path, &ds, &WriteOptions::default()).unwrap();
    let r = inspect(&path).unwrap();
    assert_eq!(r.task, Some(Task::Hopper));
    assert!(r.normalized_score.is_some());
    std::fs::remove_dir_all(&dir).ok();
}
