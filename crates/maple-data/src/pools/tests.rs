use super::*;
use crate::segment::{SegmentOptions, segment};
use crate::views::Transitions;

/// Trajectories of lengths 5, 2, 3 (S = 2, A = 1); step i has obs (i, 10 i), action i/10,
/// reward i; the first trajectory ends terminal, the others by discontinuity.
pub(super) fn toy(lengths: &[usize]) -> Trajectories {
    let m: usize = lengths.iter().sum();
    let mut t = Transitions {
        obs_dim: 2,
        act_dim: 1,
        observations: Vec::new(),
        actions: Vec::new(),
        next_observations: Vec::new(),
        rewards: Vec::new(),
        terminals: Vec::new(),
        timeouts: vec![false; m],
        source_rows: (0..m).collect(),
    };
    let mut i = 0;
    for (k, &l) in lengths.iter().enumerate() {
        for j in 0..l {
            let f = i as f32;
            t.observations.extend([f, 10.0 * f]);
            // next obs = the next step's obs inside a trajectory, a jump (1000 + i) at its end.
            if j + 1 < l {
                t.next_observations.extend([f + 1.0, 10.0 * (f + 1.0)]);
            } else {
                t.next_observations.extend([1000.0 + f, 0.0]);
            }
            t.actions.push(f / 10.0);
            t.rewards.push(f);
            t.terminals.push(k == 0 && j + 1 == l);
            i += 1;
        }
    }
    segment(t, SegmentOptions::reference())
}

pub(super) fn dims() -> PoolDims {
    PoolDims { obs_dim: 2, act_dim: 1, horizon: 3, hidden: 4 }
}

#[test]
fn env_pool_chunks_pad_and_mask() {
    let tr = toy(&[5, 2, 3]);
    assert_eq!(tr.count(), 3);
    let env = EnvPool::new(&tr, dims()).unwrap();
    // 5 → 3 + 2, 2 → 2, 3 → 3: four rows.
    assert_eq!(env.rows(), 4);
    assert_eq!(env.steps(), 10);
    let st = env.pool().storage();
    assert_eq!(st.valid, vec![1., 1., 1., 1., 1., 0., 1., 1., 0., 1., 1., 1.]);
    assert_eq!((0..4).map(|r| env.chunk_start(r)).collect::<Vec<_>>(), vec![0, 3, 5, 7]);
    // Row 1 = steps 3, 4 then padding.
    assert_eq!(&st.observations[6..12], &[3.0, 30.0, 4.0, 40.0, 0.0, 0.0]);
    assert_eq!(&st.actions[3..6], &[0.3, 0.4, 0.0]);
    assert_eq!(&st.rewards[3..6], &[3.0, 4.0, 0.0]);
    // Terminal last step of trajectory 0: next obs rewritten to its own obs.
    assert_eq!(&st.terminals[3..6], &[0.0, 1.0, 0.0]);
    assert_eq!(&st.next_observations[6..12], &[4.0, 40.0, 4.0, 40.0, 0.0, 0.0]);
    // Last actions: zero at a trajectory start, else the previous action.
    assert_eq!(&st.last_actions[0..3], &[0.0, 0.0, 0.1]);
    assert_eq!(&st.last_actions[3..6], &[0.2, 0.3, 0.0]);
    assert_eq!(&st.last_actions[6..9], &[0.0, 0.5, 0.0]);
    // r_{t−1} (step i's reward is i): zero at a trajectory start (steps 0 and 5), the
    // previous step's reward inside one, also across a chunk boundary (step 3).
    assert_eq!(&st.last_rewards[0..9], &[0.0, 0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 5.0, 0.0]);
    // Row 2 (trajectory 1, steps 5, 6) ends with a discontinuity, not a terminal.
    assert_eq!(&st.terminals[6..9], &[0.0, 0.0, 0.0]);
    assert_eq!(&st.next_observations[12..16], &[6.0, 60.0, 1006.0, 0.0]);
    assert_eq!(st.valid_count(), 10);
}

pub(super) fn rows_with_tag(n: usize, tag0: f32) -> SequenceBatch {
    let mut b = SequenceBatch::new(dims(), n);
    for r in 0..n {
        let tag = tag0 + r as f32;
        for t in 0..3 {
            b.rewards[r * 3 + t] = tag;
            b.valid[r * 3 + t] = 1.0;
        }
        b.policy_hidden[r * 4..(r + 1) * 4].fill(tag);
        b.value_hidden[r * 4..(r + 1) * 4].fill(-tag);
        b.observations[r * 6..(r + 1) * 6].fill(tag);
    }
    b
}

#[test]
fn fifo_overwrites_oldest_first() {
    let mut pool = SequencePool::new(dims(), 5).unwrap();
    assert_eq!(pool.push(&rows_with_tag(3, 0.0)).unwrap(), 0);
    assert_eq!(pool.len(), 3);
    // 4 more rows tagged 3..6: slots 3, 4, then 0, 1 are overwritten (oldest first).
    assert_eq!(pool.push(&rows_with_tag(4, 3.0)).unwrap(), 3);
    assert_eq!(pool.len(), 5);
    assert_eq!(pool.head(), 2);
    let tags: Vec<f32> = (0..5).map(|r| pool.storage().rewards[r * 3]).collect();
    assert_eq!(tags, vec![5.0, 6.0, 2.0, 3.0, 4.0]);
    assert_eq!(pool.storage().policy_hidden[0], 5.0);
    assert_eq!(pool.storage().value_hidden[4], -6.0);
    // Bad dims are refused.
    let other = SequenceBatch::new(PoolDims { hidden: 5, ..dims() }, 1);
    assert!(matches!(pool.push(&other), Err(PoolError::Shape { .. })));
    assert!(SequencePool::new(dims(), 0).is_err());
    assert!(SequencePool::new(PoolDims { horizon: 0, ..dims() }, 3).is_err());
}

#[test]
fn uniform_row_sampling_and_determinism() {
    let mut pool = SequencePool::new(dims(), 8).unwrap();
    pool.push(&rows_with_tag(8, 0.0)).unwrap();
    let mut out = SequenceBatch::new(dims(), 4000);
    let mut rng = Rng::new(3);
    pool.sample(4000, &mut rng, &mut out).unwrap();
    let mut counts = [0usize; 8];
    for r in 0..4000 {
        let tag = out.rewards[r * 3] as usize;
        counts[tag] += 1;
        // Whole rows travel together.
        assert_eq!(out.policy_hidden[r * 4 + 3], tag as f32);
        assert_eq!(out.observations[r * 6 + 5], tag as f32);
    }
    for c in counts {
        // 500 expected, sd ≈ 21.
        assert!((400..600).contains(&c), "{counts:?}");
    }
    let mut again = SequenceBatch::new(dims(), 4000);
    pool.sample(4000, &mut Rng::new(3), &mut again).unwrap();
    assert_eq!(out, again);
    let empty = SequencePool::new(dims(), 2).unwrap();
    assert_eq!(empty.sample(1, &mut rng, &mut out), Err(PoolError::Empty("sequence pool")));
    assert!(matches!(pool.sample(4001, &mut rng, &mut out), Err(PoolError::BatchTooSmall { .. })));
}

/// A toy encoder over rows `(s0, s1, a_{t−1}, r_{t−1})`: h_t = 0.5 h_{t−1} + x_t[0] +
/// 0.1 x_t[2] + 0.01 x_t[3] in every hidden unit, unit j scaled by (j + 1).
fn toy_step(h: &mut [f32], x: &[f32]) {
    for (j, v) in h.iter_mut().enumerate() {
        *v = 0.5 * *v + (x[0] + 0.1 * x[2] + 0.01 * x[3]) * (j as f32 + 1.0);
    }
}

pub(super) fn toy_encoder(x: &[f32], lengths: &[usize], b: usize, t: usize, out: &mut [f32]) {
    for r in 0..b {
        let mut h = [0.0f32; 4];
        for k in 0..lengths[r] {
            toy_step(&mut h, &x[(r * t + k) * 4..(r * t + k + 1) * 4]);
            out[(r * t + k) * 4..(r * t + k + 1) * 4].copy_from_slice(&h);
        }
    }
}

#[test]
fn hidden_refresh_equals_fresh_per_trajectory_pass() {
    let tr = toy(&[5, 2, 3, 1, 4]);
    let mut env = EnvPool::new(&tr, dims()).unwrap();
    // Batches of 2 trajectories: padding and grouping must not matter.
    env.refresh_hidden(Extractor::Policy, 2, &mut toy_encoder).unwrap();
    let mut scaled = |x: &[f32], l: &[usize], b: usize, t: usize, out: &mut [f32]| {
        toy_encoder(x, l, b, t, out);
        out.iter_mut().for_each(|v| *v *= -2.0);
    };
    env.refresh_hidden(Extractor::Value, 400, &mut scaled).unwrap();
    for &(start, len) in env.trajectories() {
        let mut h = [0.0f32; 4];
        for k in 0..len {
            let i = start + k;
            assert_eq!(env.hidden(Extractor::Policy, i), &h, "step {i}");
            let v: Vec<f32> = h.iter().map(|x| -2.0 * x).collect();
            assert_eq!(env.hidden(Extractor::Value, i), &v[..], "step {i}");
            let x = [
                tr.transitions.observation(i)[0],
                tr.transitions.observation(i)[1],
                tr.last_actions[i],
                tr.last_rewards[i],
            ];
            toy_step(&mut h, &x);
        }
    }
    // Each chunk's stored start state = the per-step state at its first step.
    let st = env.pool().storage();
    for r in 0..env.rows() {
        let c = env.chunk_start(r);
        assert_eq!(&st.policy_hidden[r * 4..(r + 1) * 4], env.hidden(Extractor::Policy, c));
        assert_eq!(&st.value_hidden[r * 4..(r + 1) * 4], env.hidden(Extractor::Value, c));
    }
    // Trajectory starts are zero; a mid-trajectory chunk start (step 3) is not.
    assert_eq!(env.hidden(Extractor::Policy, 5), &[0.0; 4]);
    assert!(env.hidden(Extractor::Policy, 3)[0] != 0.0);
}

#[test]
fn rollout_starts_are_uniform_over_real_steps() {
    let tr = toy(&[5, 2, 3]);
    let mut env = EnvPool::new(&tr, dims()).unwrap();
    env.refresh_hidden(Extractor::Policy, 400, &mut toy_encoder).unwrap();
    let mut starts = RolloutStarts::new(dims(), 20_000);
    env.sample_starts(&mut Rng::new(9), &mut starts).unwrap();
    let mut counts = [0usize; 10];
    for r in 0..starts.n {
        let i = starts.steps[r];
        counts[i] += 1;
        assert_eq!(&starts.observations[r * 2..r * 2 + 2], tr.transitions.observation(i));
        assert_eq!(starts.last_actions[r], tr.last_actions[i]);
        assert_eq!(starts.last_rewards[r], tr.last_rewards[i]);
        assert_eq!(&starts.policy_hidden[r * 4..r * 4 + 4], env.hidden(Extractor::Policy, i));
    }
    // 2000 expected per step (uniform over steps, not over chunks: the chunk of 2 steps
    // does not get its steps drawn more often), sd ≈ 42.
    for c in counts {
        assert!((1800..2200).contains(&c), "{counts:?}");
    }
    let mut again = RolloutStarts::new(dims(), 20_000);
    env.sample_starts(&mut Rng::new(9), &mut again).unwrap();
    assert_eq!(starts, again);
}

#[test]
fn mixed_batches_take_int_ratio_real_rows() {
    assert_eq!(real_rows(256, 0.05), 12);
    let tr = toy(&[5, 2, 3]);
    let env = EnvPool::new(&tr, dims()).unwrap();
    let mut model = SequencePool::new(dims(), 10).unwrap();
    // Model rows are tagged with reward 100 + i; env rewards are < 10.
    model.push(&rows_with_tag(10, 100.0)).unwrap();
    let mut out = SequenceBatch::new(dims(), 256);
    let mut rng = Rng::new(1);
    sample_mixed(&env, &model, 256, 0.05, &mut rng, &mut out).unwrap();
    assert_eq!(out.rows, 256);
    let is_model: Vec<bool> = (0..256).map(|r| out.rewards[r * 3] >= 100.0).collect();
    assert!(is_model[..12].iter().all(|&m| !m));
    assert!(is_model[12..].iter().all(|&m| m));
    // Determinism and the empty-model fallback.
    let mut again = SequenceBatch::new(dims(), 256);
    sample_mixed(&env, &model, 256, 0.05, &mut Rng::new(1), &mut again).unwrap();
    assert_eq!(out, again);
    let empty = SequencePool::new(dims(), 10).unwrap();
    sample_mixed(&env, &empty, 20, 0.05, &mut rng, &mut out).unwrap();
    assert_eq!(out.rows, 20);
    assert!((0..20).all(|r| out.rewards[r * 3] < 100.0));
    assert!(sample_mixed(&env, &model, 8, 1.5, &mut rng, &mut out).is_err());
}
