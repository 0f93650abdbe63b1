use super::super::tests::{dims, rows_with_tag, toy, toy_encoder};
use super::*;
use maple_core::Rng;
use std::path::PathBuf;

fn tmp(test: &str) -> PathBuf {
    let d =
        std::env::temp_dir().join(format!("maple-data-pool-state-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Rows with random contents (every field), so nothing can match by accident.
fn random_rows(n: usize, rng: &mut Rng) -> SequenceBatch {
    let mut b = rows_with_tag(n, 0.0);
    for (_, v, _) in b.fields_mut() {
        v.iter_mut().for_each(|x| *x = rng.normal());
    }
    b
}

#[test]
fn sequence_pool_round_trip_then_continue_equals_never_saved() {
    let dir = tmp("seq");
    // Partly filled (len < capacity) and wrapped (cursor mid-ring).
    for pushes in [3, 4 + 5 + 3] {
        let mut rng = Rng::new(31);
        let mut original = SequencePool::new(dims(), 7).unwrap();
        let mut left = pushes;
        while left > 0 {
            let k = left.min(4);
            original.push(&random_rows(k, &mut rng)).unwrap();
            left -= k;
        }
        let path = dir.join(format!("pool-{pushes}.safetensors"));
        original.save(&path).unwrap();
        let mut loaded = SequencePool::load(&path).unwrap();
        assert_eq!(
            (loaded.len(), loaded.head(), loaded.capacity(), loaded.dims()),
            (original.len(), original.head(), 7, dims())
        );
        assert_eq!(loaded.storage(), original.storage());
        let mut rng2 = rng.clone();
        let (mut a, mut b) = (SequenceBatch::new(dims(), 9), SequenceBatch::new(dims(), 9));
        for step in 0..6 {
            let rows = random_rows(1 + step % 3, &mut rng);
            let rows2 = random_rows(1 + step % 3, &mut rng2);
            assert_eq!(original.push(&rows).unwrap(), loaded.push(&rows2).unwrap());
            original.sample(9, &mut rng, &mut a).unwrap();
            loaded.sample(9, &mut rng2, &mut b).unwrap();
            for ((_, x, _), (_, y, _)) in a.fields().into_iter().zip(b.fields()) {
                assert_eq!(bits(x), bits(y));
            }
        }
        assert_eq!(loaded.storage(), original.storage());
        assert_eq!((loaded.len(), loaded.head()), (original.len(), original.head()));
    }
    // An empty pool round-trips too.
    let empty = SequencePool::new(dims(), 3).unwrap();
    empty.save(&dir.join("empty")).unwrap();
    let back = SequencePool::load(&dir.join("empty")).unwrap();
    assert!(back.is_empty() && back.capacity() == 3);
    std::fs::remove_dir_all(&dir).ok();
}

/// A pool file written before the pools stored `r_{t−1}` (no `last_rewards` tensor) loads,
/// every other field intact and the previous rewards zero; a file of the current layout
/// with a `last_rewards` of the wrong shape is refused.
#[test]
fn a_pool_file_without_previous_rewards_loads_with_zeros() {
    let dir = tmp("seq-old");
    let mut rng = Rng::new(5);
    let mut pool = SequencePool::new(dims(), 6).unwrap();
    let mut rows = random_rows(4, &mut rng);
    rng.fill_normal(&mut rows.last_rewards);
    pool.push(&rows).unwrap();
    let write = |skip: &str, bad_rewards: bool, path: &Path| {
        let mut w = TensorFileWriter::new(SEQUENCE_POOL_KIND);
        for (name, values, row) in pool.store.fields() {
            if name == skip {
                continue;
            }
            let per: usize = row.iter().product();
            if bad_rewards && name == "last_rewards" {
                w.tensor(name, &[4, 2], &values[..8]);
            } else {
                w.tensor(name, &with_rows(4, &row), &values[..4 * per]);
            }
        }
        for (k, v) in [("obs_dim", 2), ("act_dim", 1), ("horizon", 3), ("hidden", 4)] {
            w.meta(k, v.to_string());
        }
        w.meta("capacity", "6").meta("len", "4").meta("head", "4");
        w.write(path).unwrap();
    };
    write("last_rewards", false, &dir.join("old"));
    let old = SequencePool::load(&dir.join("old")).unwrap();
    let (o, p) = (old.storage(), pool.storage());
    assert!(o.last_rewards.iter().all(|&r| r == 0.0));
    assert!(p.last_rewards[..4 * 3].iter().any(|&r| r != 0.0));
    assert_eq!(
        (&o.observations, &o.rewards, &o.value_hidden),
        (&p.observations, &p.rewards, &p.value_hidden)
    );
    write("", true, &dir.join("bad"));
    let e = SequencePool::load(&dir.join("bad")).unwrap_err();
    assert!(e.to_string().contains("last_rewards"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sequence_pool_refuses_damaged_and_foreign_files() {
    let dir = tmp("seq-bad");
    let mut pool = SequencePool::new(dims(), 5).unwrap();
    pool.push(&rows_with_tag(4, 0.0)).unwrap();
    let path = dir.join("pool");
    pool.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(dir.join("cut"), &bytes[..bytes.len() - 3]).unwrap();
    let e = SequencePool::load(&dir.join("cut")).unwrap_err();
    assert!(matches!(e, PoolError::File(_)) && e.to_string().contains("truncated"), "{e}");
    // A well-formed file whose shapes disagree with its dims (written by hand).
    let obs = vec![0.0f32; 4 * 3 * 5];
    let mut w = TensorFileWriter::new(SEQUENCE_POOL_KIND);
    w.tensor("observations", &[4, 3, 5], &obs)
        .meta("obs_dim", "2")
        .meta("act_dim", "1")
        .meta("horizon", "3")
        .meta("hidden", "4")
        .meta("capacity", "5")
        .meta("len", "4")
        .meta("head", "4");
    w.write(&dir.join("shape")).unwrap();
    let e = SequencePool::load(&dir.join("shape")).unwrap_err().to_string();
    assert!(e.contains("observations has shape [4, 3, 5], expected [4, 3, 2]"), "{e}");
    // An inconsistent cursor.
    w.meta("head", "1");
    w.write(&dir.join("cursor")).unwrap();
    let e = SequencePool::load(&dir.join("cursor")).unwrap_err().to_string();
    assert!(e.contains("inconsistent FIFO state: len 4, cursor 1"), "{e}");
    // An env-pool hidden-state file is not a sequence pool.
    let env = EnvPool::new(&toy(&[5, 2, 3]), dims()).unwrap();
    env.save_hidden(&dir.join("hidden")).unwrap();
    let e = SequencePool::load(&dir.join("hidden")).unwrap_err().to_string();
    assert!(e.contains("expected \"sequence_pool\""), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn env_pool_hidden_round_trip_and_mismatches() {
    let dir = tmp("env");
    let tr = toy(&[5, 2, 3]);
    let mut trained = EnvPool::new(&tr, dims()).unwrap();
    trained.refresh_hidden(Extractor::Policy, 2, &mut toy_encoder).unwrap();
    let mut neg = |x: &[f32], l: &[usize], b: usize, t: usize, out: &mut [f32]| {
        toy_encoder(x, l, b, t, out);
        out.iter_mut().for_each(|v| *v = -0.5 * *v + 0.25);
    };
    trained.refresh_hidden(Extractor::Value, 2, &mut neg).unwrap();
    let path = dir.join("hidden");
    trained.save_hidden(&path).unwrap();
    // A pool rebuilt from the dataset, then the saved states: identical to the original.
    let mut rebuilt = EnvPool::new(&tr, dims()).unwrap();
    assert_ne!(bits(&rebuilt.value_hidden), bits(&trained.value_hidden));
    rebuilt.load_hidden(&path).unwrap();
    assert_eq!(bits(&rebuilt.policy_hidden), bits(&trained.policy_hidden));
    assert_eq!(bits(&rebuilt.value_hidden), bits(&trained.value_hidden));
    assert_eq!(rebuilt.pool().storage(), trained.pool().storage());
    // Then sampling behaves exactly alike.
    let mut a = crate::pools::RolloutStarts::new(dims(), 50);
    let mut b = crate::pools::RolloutStarts::new(dims(), 50);
    trained.sample_starts(&mut Rng::new(4), &mut a).unwrap();
    rebuilt.sample_starts(&mut Rng::new(4), &mut b).unwrap();
    assert_eq!(a, b);
    // Another horizon over the same data is fine (hidden states are per step).
    let mut other_h = EnvPool::new(&tr, PoolDims { horizon: 2, ..dims() }).unwrap();
    other_h.load_hidden(&path).unwrap();
    assert_eq!(bits(&other_h.value_hidden), bits(&trained.value_hidden));
    // Other shapes or other data are refused and leave the pool untouched.
    let check = |pool: &mut EnvPool, want: &str| {
        let before = (pool.policy_hidden.clone(), pool.pool().storage().clone());
        let e = pool.load_hidden(&path).unwrap_err();
        assert!(matches!(e, PoolError::File(_)) && e.to_string().contains(want), "{e}");
        assert_eq!((pool.policy_hidden.clone(), pool.pool().storage().clone()), before);
    };
    check(&mut EnvPool::new(&tr, PoolDims { hidden: 5, ..dims() }).unwrap(), "hidden = 4");
    check(
        &mut EnvPool::new(&toy(&[5, 2, 4]), dims()).unwrap(),
        "steps = 10, this pool has steps = 11",
    );
    check(&mut EnvPool::new(&toy(&[5, 3, 2]), dims()).unwrap(), "hidden states of other data");
    // Not a hidden-state file.
    let mut seq = SequencePool::new(dims(), 2).unwrap();
    seq.push(&rows_with_tag(1, 0.0)).unwrap();
    seq.save(&dir.join("seq")).unwrap();
    let e = rebuilt.load_hidden(&dir.join("seq")).unwrap_err().to_string();
    assert!(e.contains("expected \"env_pool_hidden\""), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
