//! Training states: `n` updates, `save_state`, `load_state`, `m` updates must equal `n + m`
//! updates straight, bitwise (parameters, optimiser state and returned metrics), for both agents;
//! damaged files and files of the other kind are clear errors. The replay buffer round-trips.

use std::path::{Path, PathBuf};

use maple_agents::context_sac::{ContextSac, ContextSacConfig, ContextSacError};
use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig, SacError};
use maple_core::Rng;
use maple_data::{PoolDims, PoolError, SequenceBatch};

/// A folder of its own per test.
fn tmp(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-agents-state-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

// ------------------------------------------------------------------ context SAC

fn tiny_context(frozen: bool) -> ContextSacConfig {
    let mut c = ContextSacConfig::new(3, 2);
    (c.rnn_hidden, c.embed_dim, c.batch_rows, c.horizon) = (6, 3, 4, 3);
    c.actor_hidden = vec![8, 8];
    c.critic_hidden = vec![8, 8];
    c.freeze_policy_extractor = frozen;
    c.q_target_bounds = Some((-50.0, 50.0));
    c
}

/// Random windows with prefix masks; batch `k` has `1 + k % 4` rows (so partial batches, whose
/// scratch rows past `rows` hold stale values, are exercised too).
fn context_batches(c: &ContextSacConfig, count: usize) -> Vec<SequenceBatch> {
    let dims = PoolDims {
        obs_dim: c.obs_dim,
        act_dim: c.act_dim,
        horizon: c.horizon,
        hidden: c.rnn_hidden,
    };
    let mut rng = Rng::new(77);
    (0..count)
        .map(|k| {
            let mut b = SequenceBatch::new(dims, c.batch_rows);
            b.rows = 1 + k % c.batch_rows;
            for v in [
                &mut b.observations,
                &mut b.next_observations,
                &mut b.actions,
                &mut b.last_actions,
                &mut b.policy_hidden,
                &mut b.value_hidden,
            ] {
                v.iter_mut().for_each(|x| *x = rng.uniform_range(-0.9, 0.9));
            }
            b.rewards.iter_mut().for_each(|x| *x = rng.uniform_range(-1.0, 1.0));
            let h = c.horizon;
            for r in 0..c.batch_rows {
                let len = 1 + rng.below(h);
                for t in 0..h {
                    b.valid[r * h + t] = if t < len { 1.0 } else { 0.0 };
                }
                b.terminals[r * h + len - 1] = if rng.uniform() < 0.3 { 1.0 } else { 0.0 };
            }
            b
        })
        .collect()
}

/// Bitwise fingerprint of one update's metrics (`Debug` prints the shortest round-trip form).
fn metrics_key<T: std::fmt::Debug>(m: &T) -> String {
    format!("{m:?}")
}

#[test]
fn context_sac_resume_equals_uninterrupted_bitwise() {
    let dir = tmp("context");
    for frozen in [false, true] {
        let c = tiny_context(frozen);
        let (n, m) = (6, 7);
        let batches = context_batches(&c, n + m);
        // Straight: n + m updates.
        let mut straight = ContextSac::new(c.clone(), &mut Rng::new(3)).unwrap();
        let mut rng_a = Rng::new(11);
        let want: Vec<String> =
            batches.iter().map(|b| metrics_key(&straight.update(b, &mut rng_a).unwrap())).collect();
        // n updates, save, drop, load, m updates with the same generator stream.
        let mut first = ContextSac::new(c.clone(), &mut Rng::new(3)).unwrap();
        let mut rng_b = Rng::new(11);
        let mut got: Vec<String> = batches[..n]
            .iter()
            .map(|b| metrics_key(&first.update(b, &mut rng_b).unwrap()))
            .collect();
        let path = dir.join(format!("ctx-{frozen}.safetensors"));
        first.save_state(&path).unwrap();
        drop(first);
        let mut resumed = ContextSac::load_state(&path).unwrap();
        assert_eq!(resumed.updates(), n as u64);
        assert_eq!(resumed.config(), &c);
        got.extend(
            batches[n..].iter().map(|b| metrics_key(&resumed.update(b, &mut rng_b).unwrap())),
        );
        assert_eq!(got, want, "frozen = {frozen}");
        assert_eq!(bits(&resumed.policy_params().data), bits(&straight.policy_params().data));
        assert_eq!(bits(&resumed.value_params().data), bits(&straight.value_params().data));
        assert_eq!(bits(&resumed.target_params().data), bits(&straight.target_params().data));
        assert_eq!(resumed.alpha().to_bits(), straight.alpha().to_bits());
        assert_eq!(resumed.updates(), straight.updates());
        // The optimisers too: both full states write byte-identical files.
        let (pa, pb) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
        straight.save_state(&pa).unwrap();
        resumed.save_state(&pb).unwrap();
        assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());

        // The inference checkpoint (no Adam moments) does not resume bitwise: the comparison
        // above can fail.
        let mut again = ContextSac::new(c.clone(), &mut Rng::new(3)).unwrap();
        let mut rng_c = Rng::new(11);
        for b in &batches[..n] {
            again.update(b, &mut rng_c).unwrap();
        }
        let ck = dir.join("inference.safetensors");
        again.save(&ck).unwrap();
        let mut cold = ContextSac::load(&ck).unwrap();
        for b in &batches[n..] {
            cold.update(b, &mut rng_c).unwrap();
        }
        assert_ne!(bits(&cold.value_params().data), bits(&straight.value_params().data));
        // ... and is not accepted as a training state.
        let e = ContextSac::load_state(&ck).unwrap_err().to_string();
        assert!(e.contains("not a training-state file"), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

// ------------------------------------------------------------------ plain SAC

fn tiny_sac() -> SacConfig {
    let mut c = SacConfig::new(3, 2);
    c.hidden = vec![16, 16];
    c.batch_size = 8;
    c
}

fn filled_buffer(cap: usize, pushes: usize, rng: &mut Rng) -> ReplayBuffer {
    let mut buf = ReplayBuffer::new(cap, 3, 2);
    for _ in 0..pushes {
        push_random(&mut buf, rng);
    }
    buf
}

fn push_random(buf: &mut ReplayBuffer, rng: &mut Rng) {
    let s: Vec<f32> = (0..3).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let a: Vec<f32> = (0..2).map(|_| rng.uniform_range(-0.9, 0.9)).collect();
    let s2: Vec<f32> = s.iter().map(|x| x + 0.1 * a[0]).collect();
    buf.push(&s, &a, s[0] - a[1], &s2, rng.uniform() < 0.1);
}

#[test]
fn sac_resume_equals_uninterrupted_bitwise() {
    let dir = tmp("sac");
    let c = tiny_sac();
    let buf = filled_buffer(64, 50, &mut Rng::new(4));
    let (n, m) = (9, 8);
    // Update `i` samples `1 + i % 8` rows (partial batches too).
    let run = |sac: &mut Sac, rng: &mut Rng, updates: std::ops::Range<usize>| -> Vec<String> {
        let mut batch = Batch::new(8, 3, 2);
        updates
            .map(|i| {
                buf.sample(1 + i % 8, rng, &mut batch);
                metrics_key(&sac.update(&batch, rng))
            })
            .collect()
    };
    let mut straight = Sac::new(c.clone(), &mut Rng::new(2)).unwrap();
    let mut rng_a = Rng::new(5);
    let want = run(&mut straight, &mut rng_a, 0..n + m);
    let mut first = Sac::new(c.clone(), &mut Rng::new(2)).unwrap();
    let mut rng_b = Rng::new(5);
    let mut got = run(&mut first, &mut rng_b, 0..n);
    let path = dir.join("sac.safetensors");
    first.save_state(&path).unwrap();
    drop(first);
    let mut resumed = Sac::load_state(&path).unwrap();
    assert_eq!((resumed.updates(), resumed.config()), (n as u64, &c));
    got.extend(run(&mut resumed, &mut rng_b, n..n + m));
    assert_eq!(got, want);
    assert_eq!(bits(&resumed.actor_params().data), bits(&straight.actor_params().data));
    let obs = [0.1f32, -0.2, 0.3, 0.5, 0.0, -0.5];
    let act = [0.2f32, -0.1, 0.0, 0.7];
    let (q1, q2) = straight.q_values(&obs, &act, 2);
    let (r1, r2) = resumed.q_values(&obs, &act, 2);
    assert_eq!((bits(&q1), bits(&q2)), (bits(&r1), bits(&r2)));
    let (pa, pb) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
    straight.save_state(&pa).unwrap();
    resumed.save_state(&pb).unwrap();
    assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

// ------------------------------------------------------------------ bad files

fn expect_context_err(path: &Path, want: &str) {
    match ContextSac::load_state(path) {
        Err(e @ ContextSacError::State(_)) => {
            assert!(e.to_string().contains(want), "{}: {e}", path.display())
        }
        Err(e) => panic!("{}: unexpected error kind {e}", path.display()),
        Ok(_) => panic!("{}: loaded", path.display()),
    }
}

fn expect_sac_err(path: &Path, want: &str) {
    match Sac::load_state(path) {
        Err(e @ SacError::State(_)) => {
            assert!(e.to_string().contains(want), "{}: {e}", path.display())
        }
        Err(e) => panic!("{}: unexpected error kind {e}", path.display()),
        Ok(_) => panic!("{}: loaded", path.display()),
    }
}

#[test]
fn damaged_and_foreign_state_files_are_clear_errors() {
    let dir = tmp("bad");
    let ctx_path = dir.join("ctx.safetensors");
    let sac_path = dir.join("sac.safetensors");
    ContextSac::new(tiny_context(false), &mut Rng::new(0)).unwrap().save_state(&ctx_path).unwrap();
    Sac::new(tiny_sac(), &mut Rng::new(0)).unwrap().save_state(&sac_path).unwrap();
    // The other agent's kind.
    expect_context_err(
        &sac_path,
        "holds a \"sac_state\" training state, expected \"context_sac_state\"",
    );
    expect_sac_err(
        &ctx_path,
        "holds a \"context_sac_state\" training state, expected \"sac_state\"",
    );
    // An inference checkpoint of the same agent.
    let ck = dir.join("ck.safetensors");
    Sac::new(tiny_sac(), &mut Rng::new(0)).unwrap().save(&ck).unwrap();
    expect_sac_err(&ck, "not a training-state file");
    for (src, which) in [(&ctx_path, "ctx"), (&sac_path, "sac")] {
        let bytes = std::fs::read(src).unwrap();
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            ("truncated", bytes[..bytes.len() * 2 / 3].to_vec(), "truncated"),
            ("header-only", bytes[..12].to_vec(), "does not fit"),
            (
                "flipped",
                {
                    let mut b = bytes.clone();
                    let i = b.len() - 5;
                    b[i] ^= 0x01;
                    b
                },
                "digest mismatch",
            ),
            ("garbage", b"definitely not a safetensors file".to_vec(), "damaged"),
        ];
        for (name, content, want) in cases {
            let p = dir.join(format!("{which}-{name}"));
            std::fs::write(&p, content).unwrap();
            if which == "ctx" {
                expect_context_err(&p, want);
            } else {
                expect_sac_err(&p, want);
            }
        }
    }
    expect_sac_err(&dir.join("missing.safetensors"), "cannot open");
    std::fs::remove_dir_all(&dir).ok();
}
// ------------------------------------------------------------------ replay buffer

#[test]
fn replay_buffer_round_trip_then_continue_equals_never_saved() {
    let dir = tmp("replay");
    // Not full yet (len < capacity) and wrapped around (the cursor mid-ring).
    for pushes in [13, 57] {
        let mut rng = Rng::new(21);
        let mut original = filled_buffer(20, pushes, &mut rng);
        let path = dir.join(format!("replay-{pushes}.safetensors"));
        original.save(&path).unwrap();
        let mut loaded = ReplayBuffer::load(&path).unwrap();
        assert_eq!((loaded.len(), loaded.capacity()), (original.len(), 20));
        let mut rng2 = rng.clone();
        // Push and sample on both: identical batches.
        for _ in 0..15 {
            push_random(&mut original, &mut rng);
            push_random(&mut loaded, &mut rng2);
            let (mut ba, mut bb) = (Batch::new(6, 3, 2), Batch::new(6, 3, 2));
            original.sample(6, &mut rng, &mut ba);
            loaded.sample(6, &mut rng2, &mut bb);
            for (x, y) in [(&ba.obs, &bb.obs), (&ba.act, &bb.act), (&ba.rew, &bb.rew)] {
                assert_eq!(bits(x), bits(y));
            }
            assert_eq!((bits(&ba.next_obs), bits(&ba.done)), (bits(&bb.next_obs), bits(&bb.done)));
        }
        // Saving both again gives the same bytes (contents, cursor, length).
        let (pa, pb) = (dir.join("a"), dir.join("b"));
        original.save(&pa).unwrap();
        loaded.save(&pb).unwrap();
        assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    }
    // Another kind of file, damage.
    let sac_path = dir.join("sac.safetensors");
    Sac::new(tiny_sac(), &mut Rng::new(0)).unwrap().save_state(&sac_path).unwrap();
    let e = ReplayBuffer::load(&sac_path).unwrap_err();
    assert!(
        matches!(e, PoolError::File(_)) && e.to_string().contains("expected \"replay_buffer\""),
        "{e}"
    );
    let good = dir.join("replay-13.safetensors");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(dir.join("cut"), &bytes[..bytes.len() - 8]).unwrap();
    assert!(ReplayBuffer::load(&dir.join("cut")).unwrap_err().to_string().contains("truncated"));
    std::fs::remove_dir_all(&dir).ok();
}
