//! Each reader on fixtures covering the variants the readers support: D4RL v2 (float32, bool flags,
//! infos, metadata), v0 (float64, [N,1], no timeouts, no next_observations), gzip-chunked
//! `libver="latest"`, Minari (id order, int64/uint64 seeds, T+1 observations), NPZ (D4RL keys,
//! mapped keys).

mod common;
use common::{act, fixture, obs};
use maple_data::*;

#[test]
fn d4rl_v2_reads_every_column_exactly() {
    let ds = read_d4rl(fixture("hopper-medium-v2.hdf5"), &ReadOptions::default()).unwrap();
    assert_eq!((ds.len(), ds.obs_dim(), ds.act_dim()), (60, 11, 3));
    assert_eq!(ds.observation(7)[4], obs(7, 4));
    assert_eq!(ds.row(7).action, &[act(7, 0), act(7, 1), act(7, 2)]);
    assert_eq!(ds.rewards()[9], 4.5);
    let terminal_rows: Vec<usize> = (0..60).filter(|&i| ds.terminals()[i]).collect();
    let timeout_rows: Vec<usize> = (0..60).filter(|&i| ds.timeouts()[i]).collect();
    assert_eq!(terminal_rows, vec![19, 49]);
    assert_eq!(timeout_rows, vec![44, 49]);
    let next = ds.next_observations().unwrap();
    assert_eq!(next[3 * 11], obs(4, 0));
    assert_eq!(next[19 * 11], obs(19, 0) + 1000.0);
    let p = ds.provenance();
    assert_eq!(p.format, Format::D4rlHdf5);
    assert_eq!(p.version.as_deref(), Some("v2"));
    assert_eq!(p.timeouts, TimeoutOrigin::File);
    assert_eq!(p.next_observations, NextObsOrigin::File);
    let qpos = ds.infos().iter().find(|i| i.key == "qpos").unwrap();
    assert_eq!(qpos.shape, vec![60, 6]);
    assert!(matches!(&qpos.data, Column::F64(v) if v[7] == 1.0));
    assert_eq!(ds.metadata_text("algorithm"), Some("SAC"));
    assert_eq!(ds.metadata_text("policy/nonlinearity"), Some("relu"));
    let it = ds.metadata().iter().find(|m| m.key == "iteration").unwrap();
    assert_eq!(it.value, MetaValue::Numeric { shape: vec![], data: Column::I32(vec![420]) });
    let w = ds.metadata().iter().find(|m| m.key == "policy/fc0/weight").unwrap();
    assert!(matches!(&w.value, MetaValue::Numeric { shape, .. } if shape == &vec![4, 11]));
    let dtypes: Vec<(&str, &str)> =
        p.arrays.iter().map(|a| (a.key.as_str(), a.dtype.as_str())).collect();
    assert!(dtypes.contains(&("terminals", "bool")));
    assert!(dtypes.contains(&("infos/action_log_probs", "float64")));
}

#[test]
fn d4rl_v0_float64_column_shapes_and_counted_timeouts() {
    let opts = ReadOptions { max_episode_steps: 10, ..ReadOptions::default() };
    let ds = read_d4rl(fixture("walker2d_medium.hdf5"), &opts).unwrap();
    assert_eq!((ds.len(), ds.obs_dim(), ds.act_dim()), (40, 17, 6));
    // float64 narrowed to f32, the same value numpy's astype(float32) gives.
    assert_eq!(ds.observation(39)[16], obs(39, 16));
    assert_eq!(ds.rewards()[39], 19.5); // [N,1] squeezed
    assert!(ds.terminals()[6]); // float 1.0 flag
    assert_eq!(ds.provenance().timeouts, TimeoutOrigin::Counted { max_episode_steps: 10 });
    assert_eq!(ds.provenance().next_observations, NextObsOrigin::Absent);
    assert_eq!(ds.provenance().version, None);
    // Counting as D4RL: terminal at 6 resets the counter (to 1, D4RL's quirk), so the next
    // episode (rows 7..) times out at row 15, then every 10 rows.
    let timeouts: Vec<usize> = (0..40).filter(|&i| ds.timeouts()[i]).collect();
    assert_eq!(timeouts, vec![15, 25, 35]);
    assert!(ds.next_observations().is_none());
    let err = ds.transitions(NextObsView::FileNextObs).unwrap_err();
    assert!(matches!(&err, DataError::MissingKey { key, .. } if key == "next_observations"));
    assert!(err.to_string().contains("QLearning"), "{err}");
    // The default 1000-step counting finds no timeout in 40 rows.
    let ds = read_d4rl(fixture("walker2d_medium.hdf5"), &ReadOptions::default()).unwrap();
    assert!(ds.timeouts().iter().all(|t| !t));
}

#[test]
fn d4rl_gzip_shuffle_chunked_latest_format() {
    let ds =
        read_d4rl(fixture("halfcheetah-expert-v2.gzip.hdf5"), &ReadOptions::default()).unwrap();
    assert_eq!((ds.len(), ds.obs_dim(), ds.act_dim()), (30, 17, 6));
    assert_eq!(ds.observation(29)[16], obs(29, 16));
    assert_eq!(ds.row(29).action[5], act(29, 5));
    assert!(ds.timeouts()[14] && ds.timeouts()[29]);
    assert_eq!(ds.next_observations().unwrap()[14 * 17], obs(14, 0) + 1000.0);
}

#[test]
fn minari_episodes_in_id_order_with_both_seed_types() {
    let ds = read_minari(fixture("minari/pointy/toy-v0"), &ReadOptions::default()).unwrap();
    let info = ds.minari().unwrap();
    let ids: Vec<u64> = info.episodes.iter().map(|e| e.id).collect();
    assert_eq!(ids, (0..12).collect::<Vec<_>>(), "ordered by id, not by group name");
    for e in &info.episodes {
        assert_eq!(e.seed, Some(100 + e.id), "int64 and uint64 seeds both read");
        assert_eq!(e.len as u64, 2 + e.id % 4);
        assert_eq!(e.group, format!("episode_{}", e.id));
    }
    assert_eq!(ds.len(), info.episodes.iter().map(|e| e.len).sum::<usize>());
    assert_eq!(info.metadata.dataset_id.as_deref(), Some("pointy/toy-v0"));
    assert_eq!(info.metadata.ref_max_score, Some(100.0));
    assert_eq!(ds.provenance().version.as_deref(), Some("v0"));
    // T + 1 observations: next obs is the episode's own following observation, including at
    // the last step.
    let e10 = &info.episodes[10];
    let next = ds.next_observations().unwrap();
    let last = e10.start + e10.len - 1;
    let expect_last_next = (100.0 * 10.0 + e10.len as f64) as f32; // obs[T, 0] of episode 10
    assert_eq!(next[last * 4], expect_last_next);
    assert_eq!(ds.observation(e10.start)[0], 1000.0);
    // Flags: k % 3 == 0 terminated, 1 truncated, 2 neither (read as truncated).
    let eps = ds.episodes();
    assert_eq!(eps.len(), 12);
    for (k, ep) in eps.iter().enumerate() {
        let want = if k % 3 == 0 { EpisodeEnd::Terminated } else { EpisodeEnd::Truncated };
        assert_eq!(ep.end, want, "episode {k}");
        assert_eq!(ep.rewards[0], k as f32);
    }
    // The folder, its data/ folder and main_data.hdf5 itself are all accepted.
    for p in ["minari/pointy/toy-v0/data", "minari/pointy/toy-v0/data/main_data.hdf5"] {
        let again = read_minari(fixture(p), &ReadOptions::default()).unwrap();
        assert_eq!(again.observations(), ds.observations());
    }
    assert_eq!(detect_format(fixture("minari/pointy/toy-v0")).unwrap(), Format::Minari);
}

#[test]
fn npz_with_d4rl_names() {
    let ds =
        read_npz(fixture("hopper-random-v2.npz"), &NpzKeys::default(), &ReadOptions::default())
            .unwrap();
    assert_eq!((ds.len(), ds.obs_dim(), ds.act_dim()), (12, 3, 2));
    assert_eq!(ds.observation(11)[2], obs(11, 2));
    assert_eq!(ds.rewards()[11], 5.5); // [N,1] squeezed
    assert!(ds.terminals()[4] && ds.timeouts()[9]);
    assert_eq!(ds.provenance().format, Format::Npz);
    assert_eq!(ds.next_observations().unwrap()[4 * 3], obs(4, 0) + 1000.0);
    let via_detect = read_dataset(fixture("hopper-random-v2.npz"), &ReadOptions::default());
    assert_eq!(via_detect.unwrap().observations(), ds.observations());
}

#[test]
fn npz_with_a_key_mapping() {
    let keys = NpzKeys {
        observations: "obs".into(),
        actions: "action".into(),
        rewards: "reward".into(),
        terminals: "done".into(),
        timeouts: None,
        next_observations: Some("next_obs".into()), // absent in the file: optional
    };
    let opts = ReadOptions { max_episode_steps: 5, ..ReadOptions::default() };
    let ds = read_npz(fixture("custom_keys.npz"), &keys, &opts).unwrap();
    assert_eq!((ds.len(), ds.obs_dim(), ds.act_dim()), (12, 3, 2));
    assert_eq!(ds.observation(5)[1], obs(5, 1)); // float64 narrowed
    assert!(ds.terminals()[4]); // float32 done flags
    assert_eq!(ds.provenance().timeouts, TimeoutOrigin::Counted { max_episode_steps: 5 });
    assert!(ds.next_observations().is_none());
    // With the default keys the error lists what the archive holds.
    let err = read_npz(fixture("custom_keys.npz"), &NpzKeys::default(), &opts).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, DataError::MissingKey { .. }));
    assert!(msg.contains("`observations`") && msg.contains("\"obs\""), "{msg}");
}
