use super::*;
use maple_data::pools::PoolDims;

/// A buffer whose transition `i` has reward `base + i` (and observation `[base + i]`).
fn buffer(base: f32, n: usize) -> ReplayBuffer {
    let mut b = ReplayBuffer::new(n, 1, 1);
    for i in 0..n {
        let v = base + i as f32;
        b.push(&[v], &[0.0], v, &[v], false);
    }
    b
}

/// The mixed batch draws its real rows first, then its model rows, from one stream: the same
/// rows as sampling each buffer in turn; an empty model buffer gives an all-real batch.
#[test]
fn a_mixed_batch_is_real_rows_then_model_rows() {
    let (real, model) = (buffer(0.0, 50), buffer(1000.0, 50));
    let mut out = Batch::new(20, 1, 1);
    sample_mixed(&real, &model, 20, 0.25, &mut Rng::new(3), &mut out);
    assert_eq!(out.len, 20);
    let (mut rng, mut a, mut b) = (Rng::new(3), Batch::new(5, 1, 1), Batch::new(15, 1, 1));
    real.sample(5, &mut rng, &mut a);
    model.sample(15, &mut rng, &mut b);
    assert_eq!(out.rew, [a.rew, b.rew].concat());
    assert!(out.rew[..5].iter().all(|&r| r < 1000.0) && out.rew[5..].iter().all(|&r| r >= 1000.0));
    assert_eq!(out.obs, out.rew);
    let empty = ReplayBuffer::new(4, 1, 1);
    sample_mixed(&real, &empty, 20, 0.25, &mut Rng::new(3), &mut out);
    assert!(out.rew.iter().all(|&r| r < 1000.0));
}

/// Only the valid steps of rollout windows enter the buffer, in step order, with their
/// terminal flags.
#[test]
fn windows_push_their_valid_steps() {
    let mut w = SequenceBatch::new(PoolDims { hidden: 1, ..PoolDims::new(1, 1, 3) }, 2);
    w.rows = 2;
    for k in 0..6 {
        w.observations[k] = k as f32;
        w.next_observations[k] = k as f32 + 0.5;
        w.rewards[k] = 10.0 * k as f32;
    }
    w.valid.copy_from_slice(&[1.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
    w.terminals[1] = 1.0;
    let mut b = ReplayBuffer::new(10, 1, 1);
    b.push_windows(&w);
    assert_eq!(b.len(), 3);
    let mut out = Batch::new(3, 1, 1);
    // A 3-row buffer sampled many times shows exactly its three rewards.
    let mut seen = std::collections::BTreeSet::new();
    let mut rng = Rng::new(0);
    for _ in 0..20 {
        b.sample(3, &mut rng, &mut out);
        for r in 0..3 {
            assert_eq!(out.next_obs[r] - out.obs[r], 0.5);
            seen.insert((out.rew[r] as i32, out.done[r] as i32));
        }
    }
    let want: Vec<(i32, i32)> = vec![(0, 0), (10, 1), (30, 0)];
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), want);
}
