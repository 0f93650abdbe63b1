use super::*;
use maple_agents::context_sac::ContextSac;
use maple_data::PoolDims;
use maple_dynamics::{Ensemble, MemberSet, Penalty};

/// Exact model, S = 2 (hopper-like termination is not used: walker2d needs S ≥ 2 too, we
/// use HalfCheetah with the official rule: terminates iff some |dim| ≥ 100).
/// Member k: s′ = s + a + (k, 0), r = 10·k + s[0], U = 3·(k + 1) (so clip 5 bites for
/// k ≥ 1). No randomness.
struct Exact {
    elites: Vec<usize>,
    seen: Vec<Vec<usize>>,
}
impl RolloutModel for Exact {
    fn elites(&self) -> &[usize] {
        &self.elites
    }
    fn step(
        &mut self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        _rng: &mut Rng,
        reward: &mut [f32],
        next: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError> {
        self.seen.push(members.to_vec());
        for (r, &k) in members.iter().enumerate() {
            next[2 * r] = obs[2 * r] + act[r] + k as f32;
            next[2 * r + 1] = obs[2 * r + 1] + act[r];
            reward[r] = 10.0 * k as f32 + obs[2 * r];
            penalty[r] = 3.0 * (k as f32 + 1.0);
        }
        Ok(())
    }
}

/// Acts `a = last_a + 1` (A = 1) and counts steps in the hidden state (hidden = 1).
struct Counter;
impl RolloutPolicy for Counter {
    fn act_batch(
        &mut self,
        x: StepInput<'_>,
        _rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        for r in 0..x.n {
            action[r] = x.last_action[r] + 1.0;
            new_hidden[r] = x.hidden[r] + 1.0;
        }
    }
    /// The value state counts down.
    fn value_step(&mut self, x: StepInput<'_>, nh: &mut [f32]) {
        for (n, h) in nh.iter_mut().zip(x.hidden).take(x.n) {
            *n = h - 1.0;
        }
    }
}

/// A rollout of `H = 7` stored in windows of `W = 3`: the same steps as one window of 7, cut
/// into rows of 3 (the last padded), each row starting from both extractors' states at its
/// first step, and the row that would begin after its trajectory's termination dropped.
#[test]
fn a_rollout_in_windows_holds_the_same_steps_cut_at_the_window() {
    // Start 0 (s₀ = 90) reaches 100 at step 3 and terminates there; start 1 never does.
    let st = starts(&[90.0, 0.0]);
    let one = |window: Option<usize>, rows: usize| {
        let c = RolloutConfig { window, ..cfg(7, ModelChoice::PerTrajectory) };
        let mut out = SequenceBatch::new(dims(c.window()), rows);
        let mut model = Exact { elites: vec![0], seen: vec![] };
        let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
        let stats = rollout(&mut Counter, &mut model, &st, &c, &bounds, &mut Rng::new(5), &mut out)
            .unwrap();
        (out, stats)
    };
    let (whole, whole_stats) = one(None, 2);
    assert_eq!(whole.rows, 2);
    // Too small an output for ⌈7/3⌉ = 3 windows per start is refused.
    let c = RolloutConfig { window: Some(3), ..cfg(7, ModelChoice::PerTrajectory) };
    let mut small = SequenceBatch::new(dims(3), 5);
    let e = rollout(
        &mut Counter,
        &mut Exact { elites: vec![0], seen: vec![] },
        &st,
        &c,
        &RolloutBounds::unbounded(2, -1e9, 1e9),
        &mut Rng::new(5),
        &mut small,
    );
    assert!(matches!(e, Err(RolloutError::Shape { expected: 6, .. })), "{e:?}");
    let (cut, stats) = one(Some(3), 6);
    assert_eq!(stats, whole_stats);
    // Start 0 keeps windows 0 and 1 (steps 0-2, 3-5; it ends at step 3), start 1 all three.
    assert_eq!(cut.rows, 5);
    let kept = [(0, 0), (0, 1), (1, 0), (1, 1), (1, 2)];
    for (row, &(r, k)) in kept.iter().enumerate() {
        // Counter: the policy state counts steps up from 7 + r, the value state down from
        // −1 − r, and neither moves after a termination.
        let steps = (3 * k).min(if r == 0 { 4 } else { 7 }) as f32;
        assert_eq!(cut.policy_hidden[row], 7.0 + r as f32 + steps, "row {row}");
        assert_eq!(cut.value_hidden[row], -1.0 - r as f32 - steps, "row {row}");
        for c in 0..3 {
            let (i, got) = (3 * k + c, row * 3 + c);
            if i >= 7 {
                assert_eq!(cut.valid[got], 0.0, "padding of row {row}");
                continue;
            }
            let want = r * 7 + i;
            assert_eq!(cut.valid[got], whole.valid[want], "row {row} step {i}");
            assert_eq!(cut.rewards[got], whole.rewards[want]);
            assert_eq!(cut.terminals[got], whole.terminals[want]);
            assert_eq!(cut.actions[got], whole.actions[want]);
            assert_eq!(cut.last_actions[got], whole.last_actions[want]);
            assert_eq!(
                cut.observations[got * 2..got * 2 + 2],
                whole.observations[want * 2..want * 2 + 2]
            );
            assert_eq!(
                cut.next_observations[got * 2..got * 2 + 2],
                whole.next_observations[want * 2..want * 2 + 2]
            );
        }
    }
    assert_eq!(whole.terminals[3], 1.0, "start 0 terminates at step 3");
    assert_eq!(cut.valid_count(), whole.valid_count());
    // A window longer than the horizon is refused.
    let bad = RolloutConfig { window: Some(8), ..cfg(7, ModelChoice::PerTrajectory) };
    assert!(matches!(bad.validate(), Err(RolloutError::Config { field: "window", .. })));
}

fn dims(h: usize) -> PoolDims {
    PoolDims { hidden: 1, ..PoolDims::new(2, 1, h) }
}

fn cfg(h: usize, choice: ModelChoice) -> RolloutConfig {
    RolloutConfig {
        task: Task::HalfCheetah,
        termination: Variant::MapleOfficial,
        horizon: h,
        window: None,
        lambda: 0.5,
        penalty_clip: 5.0,
        model_choice: choice,
        reward_clip: RewardClip::None,
    }
}

fn starts(first: &[f32]) -> RolloutStarts {
    let mut st = RolloutStarts::new(dims(1), first.len());
    for (r, &x) in first.iter().enumerate() {
        st.observations[2 * r] = x;
        st.observations[2 * r + 1] = 0.0;
        st.last_actions[r] = 0.0;
        st.policy_hidden[r] = 7.0 + r as f32;
        st.value_hidden[r] = -1.0 - r as f32;
    }
    st
}

/// `RolloutStarts::members` fixes each row's member for every step, whatever the model
/// choice (Appendix F.5's per-member rollouts); a list of the wrong length is an error.
#[test]
fn given_members_are_used_for_every_step() {
    let h = 3;
    for choice in [ModelChoice::PerTrajectory, ModelChoice::PerStep] {
        let mut model = Exact { elites: vec![0], seen: vec![] };
        let mut out = SequenceBatch::new(dims(h), 2);
        let mut st = starts(&[0.0, 1.0]);
        st.members = Some(vec![2, 5]);
        let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
        let cfg = cfg(h, choice);
        rollout(&mut Counter, &mut model, &st, &cfg, &bounds, &mut Rng::new(3), &mut out).unwrap();
        assert_eq!(model.seen, vec![vec![2, 5]; h], "{choice:?}");
        // Member k adds k to s′[0] (the Exact model): row 0 on member 2 from 0 with a = 1.
        assert_eq!(out.next_observations[0], 0.0 + 1.0 + 2.0);
        st.members = Some(vec![2]);
        let e = rollout(&mut Counter, &mut model, &st, &cfg, &bounds, &mut Rng::new(3), &mut out);
        assert!(matches!(e, Err(RolloutError::Shape { what: "starts.members", .. })), "{e:?}");
    }
}

#[test]
fn windows_penalties_masks_and_terminations_are_exact() {
    // One member (k = 0): s′[0] = s[0] + a, a = 1, 2, 3, 4; s′[1] = s[1] + a.
    // Row 0 starts at 0: s[0] = 0, 1, 3, 6, 10: never terminates (|dim| < 100).
    // Row 1 starts at 95: s′ = 96, 98 (alive), 101 at step 2 → terminal, step 3 masked.
    let h = 4;
    let mut model = Exact { elites: vec![0], seen: vec![] };
    let mut out = SequenceBatch::new(dims(h), 2);
    let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
    let st = rollout(
        &mut Counter,
        &mut model,
        &starts(&[0.0, 95.0]),
        &cfg(h, ModelChoice::PerTrajectory),
        &bounds,
        &mut Rng::new(1),
        &mut out,
    )
    .unwrap();
    assert_eq!(out.rows, 2);
    let s0: Vec<f32> = (0..h).map(|i| out.observations[2 * i]).collect();
    assert_eq!(s0, [0.0, 1.0, 3.0, 6.0]);
    let n0: Vec<f32> = (0..h).map(|i| out.next_observations[2 * i]).collect();
    assert_eq!(n0, [1.0, 3.0, 6.0, 10.0]);
    assert_eq!(out.actions[..h], [1.0, 2.0, 3.0, 4.0]);
    assert_eq!(out.last_actions[..h], [0.0, 1.0, 2.0, 3.0]);
    // U = 3 (below the clip 5), λ = 0.5: r̃ = s[0] − 1.5.
    assert_eq!(out.rewards[..h], [-1.5, -0.5, 1.5, 4.5]);
    assert_eq!(out.valid[..h], [1.0; 4]);
    assert_eq!(out.terminals[..h], [0.0; 4]);
    // Row 1.
    let n1: Vec<f32> = (0..h).map(|i| out.next_observations[(h + i) * 2]).collect();
    assert_eq!(n1[..3], [96.0, 98.0, 101.0]);
    assert_eq!(out.valid[h..2 * h], [1.0, 1.0, 1.0, 0.0]);
    assert_eq!(out.terminals[h..2 * h], [0.0, 0.0, 1.0, 0.0]);
    // Start hidden states stored, not the rolled ones.
    assert_eq!(out.policy_hidden[..2], [7.0, 8.0]);
    assert_eq!(out.value_hidden[..2], [-1.0, -2.0]);
    assert_eq!((st.valid_steps, st.terminated), (7, 1));
    assert_eq!(st.bound_cut, 1, "row 1 was cut by the state bound (101 ≥ 100)");
    assert!((st.penalty_mean - 3.0).abs() < 1e-12);
    assert_eq!(st.penalty_max, 3.0);
    assert_eq!(model.seen.len(), h);
    // After its termination row 1 is no longer computed: step 3 queried only row 0, and
    // row 1's masked column stands still at its last state with action and reward 0.
    assert_eq!(model.seen.iter().map(Vec::len).collect::<Vec<_>>(), [2, 2, 2, 1]);
    let c = h + 3;
    assert_eq!(out.observations[2 * c], 101.0);
    assert_eq!(out.next_observations[2 * c], 101.0);
    assert_eq!((out.actions[c], out.rewards[c]), (0.0, 0.0));
}

#[test]
fn penalty_clip_reward_clips_and_state_clip() {
    // Member 1: U = 6 → clipped to 5; r = 10 + s[0]; s′[0] = s[0] + a + 1.
    let h = 2;
    let mk = |rc| RolloutConfig { reward_clip: rc, ..cfg(h, ModelChoice::PerTrajectory) };
    let bounds = RolloutBounds {
        state_min: vec![-100.0, -100.0],
        state_max: vec![2.5, 100.0],
        reward_min: 0.0,
        reward_max: 10.5,
    };
    let run = |rc| {
        let mut model = Exact { elites: vec![1], seen: vec![] };
        let mut out = SequenceBatch::new(dims(h), 1);
        let st = rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0]),
            &mk(rc),
            &bounds,
            &mut Rng::new(0),
            &mut out,
        )
        .unwrap();
        (out, st)
    };
    // Step 0: s = 0, a = 1, s′[0] = 2 (inside), r = 10. Step 1: s = 2, a = 2, s′[0] = 5 →
    // clipped to 2.5, r = 12.
    let (out, st) = run(RewardClip::None);
    assert_eq!(out.rewards[..2], [10.0 - 2.5, 12.0 - 2.5]);
    assert_eq!(out.next_observations[2], 2.5);
    assert_eq!(out.observations[2], 2.0);
    assert_eq!(st.state_clipped, 1);
    assert_eq!(st.penalty_max, 5.0);
    // Official: clip after the penalty to [0 − 5·0.5·1, 10.5].
    let (out, _) = run(RewardClip::Official { lower_scale: 1.0 });
    assert_eq!(out.rewards[..2], [7.5, 9.5]);
    // polixir: raw r clipped to [−2.5, 10.5] first, then − λU.
    let (out, _) = run(RewardClip::Polixir);
    assert_eq!(out.rewards[..2], [10.0 - 2.5, 10.5 - 2.5]);
    // Lower bounds bite.
    let low = RolloutBounds { reward_min: 11.0, ..bounds.clone() };
    let mut out = SequenceBatch::new(dims(h), 1);
    let mut model = Exact { elites: vec![1], seen: vec![] };
    rollout(
        &mut Counter,
        &mut model,
        &starts(&[0.0]),
        &RolloutConfig {
            reward_clip: RewardClip::Official { lower_scale: 1.2 },
            ..mk(RewardClip::None)
        },
        &RolloutBounds { reward_max: 100.0, ..low },
        &mut Rng::new(0),
        &mut out,
    )
    .unwrap();
    // [11 − 5·0.5·1.2, 100] = [8, 100]: 7.5 → 8, 9.5 stays.
    assert_eq!(out.rewards[..2], [8.0, 9.5]);
}

#[test]
fn member_fixed_per_trajectory_and_redrawn_per_step() {
    let h = 6;
    let n = 64;
    let first = vec![0.0; n];
    for choice in [ModelChoice::PerTrajectory, ModelChoice::PerStep] {
        let mut model = Exact { elites: vec![0, 2, 5], seen: vec![] };
        let mut out = SequenceBatch::new(dims(h), n);
        let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
        let mut c = cfg(h, choice);
        c.lambda = 0.0;
        rollout(&mut Counter, &mut model, &starts(&first), &c, &bounds, &mut Rng::new(3), &mut out)
            .unwrap();
        assert!(model.seen.iter().flatten().all(|k| [0, 2, 5].contains(k)));
        let changed = (0..n).filter(|&r| (1..h).any(|i| model.seen[i][r] != model.seen[0][r]));
        match choice {
            ModelChoice::PerTrajectory => {
                assert_eq!(changed.count(), 0);
                // Every elite is used by some row.
                for k in [0, 2, 5] {
                    assert!(model.seen[0].contains(&k));
                }
            }
            ModelChoice::PerStep => assert!(changed.count() > n / 2),
        }
    }
}

#[test]
fn same_seed_same_windows_and_bad_inputs_refused() {
    let h = 3;
    let run = |seed| {
        let mut model = Exact { elites: vec![0, 1, 2], seen: vec![] };
        let mut out = SequenceBatch::new(dims(h), 8);
        let bounds = RolloutBounds::unbounded(2, -1e9, 1e9);
        rollout(
            &mut Counter,
            &mut model,
            &starts(&[0.0; 8]),
            &cfg(h, ModelChoice::PerStep),
            &bounds,
            &mut Rng::new(seed),
            &mut out,
        )
        .unwrap();
        out.rewards
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
    let mut model = Exact { elites: vec![0], seen: vec![] };
    let bounds = RolloutBounds::unbounded(2, 0.0, 1.0);
    let mut out = SequenceBatch::new(dims(h), 8);
    let e = rollout(
        &mut Counter,
        &mut model,
        &starts(&[0.0; 8]),
        &cfg(h + 1, ModelChoice::PerStep),
        &bounds,
        &mut Rng::new(0),
        &mut out,
    );
    assert!(matches!(e, Err(RolloutError::Shape { what: "out.dims.horizon", .. })));
    let e = rollout(
        &mut Counter,
        &mut model,
        &starts(&[0.0; 8]),
        &RolloutConfig { horizon: 0, ..cfg(h, ModelChoice::PerStep) },
        &bounds,
        &mut Rng::new(0),
        &mut out,
    );
    assert!(matches!(e, Err(RolloutError::Config { field: "horizon", .. })));
}

/// A tiny fitted 3-member ensemble (2 elites) on `S = 2`, `A = 1` and its data.
/// A 3-member (2 elites) ensemble fitted for 2 epochs on 300 transitions of a linear 2-D
/// system with one action, and those transitions.
pub(crate) fn tiny_ensemble() -> (Transitions, Ensemble) {
    use maple_dynamics::{DynamicsConfig, Silent, TrainingData, fit};
    let (s, a, n) = (2usize, 1usize, 300usize);
    let mut rng = Rng::new(0);
    let obs: Vec<f32> = (0..n * s).map(|_| rng.normal()).collect();
    let act: Vec<f32> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let next: Vec<f32> = (0..n * s).map(|i| 0.9 * obs[i] + 0.3 * act[i / s]).collect();
    let t = Transitions {
        obs_dim: s,
        act_dim: a,
        rewards: (0..n).map(|i| obs[i * s]).collect(),
        observations: obs,
        actions: act,
        next_observations: next,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    let dcfg = DynamicsConfig {
        members: 3,
        elites: 2,
        hidden_units: 8,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        max_epochs: Some(2),
        ..DynamicsConfig::default()
    };
    let (ens, _) =
        fit(&TrainingData::from_transitions(&t, false).unwrap(), &dcfg, &mut Silent).unwrap();
    (t, ens)
}

/// [`ModelSampling::Mean`] writes each row's member mean and draws nothing; the default
/// samples around it.
#[test]
fn the_mean_sampling_reads_each_rows_member_mean_without_draws() {
    let (t, ens) = tiny_ensemble();
    let n = 6;
    let (obs, act) = (&t.observations[..n * 2], &t.actions[..n]);
    let members: Vec<usize> = (0..n).map(|r| r % 3).collect();
    let pred = ens.predict(obs, act, n).unwrap();
    let penalty = Penalty::MaxStdNorm { members: MemberSet::All };
    let step = |sampling, rng: &mut Rng| {
        let mut model = EnsembleModel::new(&ens, penalty).with_sampling(sampling);
        let (mut r, mut s2, mut u) = (vec![0.0; n], vec![0.0; n * 2], vec![0.0; n]);
        model.step(obs, act, &members, rng, &mut r, &mut s2, &mut u).unwrap();
        (r, s2)
    };
    let mut rng = Rng::new(3);
    let (r, next) = step(ModelSampling::Mean, &mut rng);
    assert_eq!(rng, Rng::new(3), "the mean draws nothing");
    for (row, &k) in members.iter().enumerate() {
        let m = &pred.member_mean(k)[row * 3..(row + 1) * 3];
        assert_eq!(r[row], m[0]);
        assert_eq!(next[row * 2..(row + 1) * 2], m[1..]);
    }
    let (rs, _) = step(ModelSampling::Sample, &mut rng);
    assert_ne!(rng, Rng::new(3));
    assert!(rs.iter().zip(&r).all(|(a, b)| a != b));
}

/// Windows of a real agent's rollout start from the states its extractors reach: window
/// 1's policy and value states equal each GRU run from zero over window 0's
/// `(s_t, a_{t−1}, r_{t−1})` ([`ContextSac::encoder`], the env pool's refresh path), for an
/// agent reading the previous reward (`varibad`), whose `r_{t−1}` is the previous column's
/// stored reward, across the window boundary too.
#[test]
fn later_windows_start_from_both_extractors_states() {
    use maple_agents::context_sac::ContextSacConfig;
    use maple_data::{Extractor, SequenceEncoder};
    let (s, a, hd, w) = (2usize, 1usize, 4usize, 3usize);
    let (t, ens) = tiny_ensemble();
    let mut acfg = ContextSacConfig::new(s, a);
    (acfg.rnn_hidden, acfg.actor_hidden, acfg.critic_hidden) = (hd, vec![8], vec![8]);
    acfg.reward_input = true;
    let agent = ContextSac::new(acfg, &mut Rng::new(1)).unwrap();
    let dims = PoolDims { hidden: hd, ..PoolDims::new(s, a, w) };
    let rows = 5;
    let mut st = RolloutStarts::new(dims, rows);
    Rng::new(2).fill_normal(&mut st.observations);
    st.last_rewards.fill(0.75);
    let cfg = RolloutConfig { window: Some(w), ..RolloutConfig::new(Task::HalfCheetah, 2 * w) };
    let mut out = SequenceBatch::new(dims, 2 * rows);
    let mut model = EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
    let bounds = RolloutBounds::from_transitions(&t);
    rollout(
        &mut ContextSacPolicy::new(&agent),
        &mut model,
        &st,
        &cfg,
        &bounds,
        &mut Rng::new(9),
        &mut out,
    )
    .unwrap();
    assert_eq!(out.rows, 2 * rows, "no start terminates");
    let inw = s + a + 1;
    for r in 0..rows {
        let first = 2 * r;
        // r_{t−1}: the start's, then each previous column's stored reward.
        assert_eq!(out.last_rewards[first * w], 0.75);
        for i in 1..2 * w {
            assert_eq!(out.last_rewards[first * w + i], out.rewards[first * w + i - 1]);
        }
        let mut x = vec![0.0f32; w * inw];
        for c in 0..w {
            let col = first * w + c;
            x[c * inw..c * inw + s].copy_from_slice(&out.observations[col * s..(col + 1) * s]);
            x[c * inw + s..c * inw + s + a]
                .copy_from_slice(&out.last_actions[col * a..(col + 1) * a]);
            x[c * inw + s + a] = out.last_rewards[col];
        }
        for (which, stored) in
            [(Extractor::Policy, &out.policy_hidden), (Extractor::Value, &out.value_hidden)]
        {
            let mut enc = vec![0.0f32; w * hd];
            agent.encoder(which).encode(&x, &[w], 1, w, &mut enc);
            let want = &enc[(w - 1) * hd..];
            let got = &stored[(first + 1) * hd..(first + 2) * hd];
            assert!(
                got.iter().zip(want).all(|(u, v)| (u - v).abs() < 1e-5),
                "{which:?} row {r}: {got:?} vs {want:?}"
            );
            assert!(got.iter().any(|&v| v != 0.0));
            assert!(stored[first * hd..(first + 1) * hd].iter().all(|&v| v == 0.0));
        }
    }
}

/// The real path: a tiny fitted ensemble and a context SAC, 4100 rows (two acting chunks).
#[test]
fn ensemble_and_context_sac_rollout_is_consistent_and_deterministic() {
    use maple_agents::context_sac::ContextSacConfig;
    let (s, a) = (2usize, 1usize);
    let (t, ens) = tiny_ensemble();
    let mut acfg = ContextSacConfig::new(s, a);
    acfg.rnn_hidden = 4;
    acfg.actor_hidden = vec![8];
    acfg.critic_hidden = vec![8];
    let agent = ContextSac::new(acfg, &mut Rng::new(1)).unwrap();
    let h = 3;
    let dims = PoolDims { hidden: 4, ..PoolDims::new(s, a, h) };
    let rows = ACT_CHUNK_ROWS + 4;
    let mut st = RolloutStarts::new(dims, rows);
    let mut r = Rng::new(2);
    r.fill_normal(&mut st.observations);
    r.fill_normal(&mut st.policy_hidden);
    let cfg = RolloutConfig { task: Task::HalfCheetah, ..RolloutConfig::new(Task::HalfCheetah, h) };
    let bounds = RolloutBounds::from_transitions(&t);
    let go = |choice| {
        let mut out = SequenceBatch::new(dims, rows);
        let mut model = EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
        let stats = rollout(
            &mut ContextSacPolicy::new(&agent),
            &mut model,
            &st,
            &RolloutConfig { model_choice: choice, ..cfg },
            &bounds,
            &mut Rng::new(9),
            &mut out,
        )
        .unwrap();
        (out, stats)
    };
    let (out, stats) = go(ModelChoice::PerTrajectory);
    assert_eq!(stats.valid_steps, rows * h);
    assert!(stats.penalty_mean > 0.0 && stats.penalty_max <= cfg.penalty_clip);
    assert!(out.rewards.iter().chain(&out.next_observations).all(|x| x.is_finite()));
    assert!(out.actions.iter().all(|x| x.abs() <= 1.0));
    // Column i's next observation is column i+1's observation; last actions shift.
    for row in [0, rows - 1] {
        for i in 0..h - 1 {
            let (c, d) = (row * h + i, row * h + i + 1);
            assert_eq!(
                out.next_observations[c * s..(c + 1) * s],
                out.observations[d * s..(d + 1) * s]
            );
            assert_eq!(out.actions[c], out.last_actions[d]);
        }
    }
    assert_eq!(out.policy_hidden, st.policy_hidden);
    // Same seed, same windows; a per-step member changes them.
    let (again, _) = go(ModelChoice::PerTrajectory);
    assert_eq!(again.rewards, out.rewards);
    let (per_step, _) = go(ModelChoice::PerStep);
    assert_ne!(per_step.rewards, out.rewards);
    // With the penalty over the elites only the elites are predicted, plus any other
    // member a row is given: every member of the ensemble, one per row, runs through.
    let outsider = (0..3).find(|k| !ens.elites().contains(k)).unwrap();
    let mut given = st.clone();
    given.members =
        Some((0..rows).map(|r| if r % 2 == 0 { outsider } else { ens.elites()[0] }).collect());
    let mut model = EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::Elites });
    let mut o = SequenceBatch::new(dims, rows);
    let stats = rollout(
        &mut ContextSacPolicy::new(&agent),
        &mut model,
        &given,
        &cfg,
        &bounds,
        &mut Rng::new(9),
        &mut o,
    )
    .unwrap();
    assert_eq!(stats.valid_steps, rows * h);
    assert!(o.next_observations.iter().all(|x| x.is_finite()));
}

/// Timing at the reference sizes (hopper dims, 20 × 4 × 200 members, GRU 128, [256, 256],
/// 50,000 starts × H = 10; `MAPLE_ROLLOUT_ROWS` overrides the starts). Ignored: it
/// measures, it does not check; run with
/// `cargo test -p maple-train --lib rollout_timing -- --ignored --nocapture`.
#[test]
#[ignore = "timing"]
fn rollout_timing_at_reference_sizes() {
    use maple_agents::context_sac::ContextSacConfig;
    use maple_dynamics::{DynamicsConfig, MemberSet, Silent, TrainingData, fit};
    let (s, a, n) = (11usize, 3usize, 2000usize);
    let mut rng = Rng::new(0);
    let obs: Vec<f32> = (0..n * s).map(|_| rng.normal()).collect();
    let act: Vec<f32> = (0..n * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let next: Vec<f32> = obs.iter().map(|x| 0.9 * x).collect();
    let t = Transitions {
        obs_dim: s,
        act_dim: a,
        rewards: (0..n).map(|i| obs[i * s]).collect(),
        observations: obs,
        actions: act,
        next_observations: next,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    let t_fit = std::time::Instant::now();
    let dcfg = DynamicsConfig { max_epochs: Some(1), ..DynamicsConfig::default() };
    let (ens, _) =
        fit(&TrainingData::from_transitions(&t, false).unwrap(), &dcfg, &mut Silent).unwrap();
    println!("fit: {:.1} s", t_fit.elapsed().as_secs_f64());
    let agent = ContextSac::new(ContextSacConfig::new(s, a), &mut Rng::new(1)).unwrap();
    let h = 10;
    let dims = PoolDims::new(s, a, h);
    let rows: usize =
        std::env::var("MAPLE_ROLLOUT_ROWS").ok().and_then(|v| v.parse().ok()).unwrap_or(50_000);
    let mut st = RolloutStarts::new(dims, rows);
    let mut r = Rng::new(2);
    r.fill_normal(&mut st.observations);
    st.observations.iter_mut().step_by(s).for_each(|x| *x = 1.25 + 0.01 * *x);
    st.observations.iter_mut().skip(1).step_by(s).for_each(|x| *x *= 0.01);
    let cfg = RolloutConfig::new(Task::Hopper, h);
    let bounds = RolloutBounds::from_transitions(&t);
    let mut out = SequenceBatch::new(dims, rows);
    for k in 0..2 {
        let mut model = EnsembleModel::new(&ens, Penalty::MaxStdNorm { members: MemberSet::All });
        let t0 = std::time::Instant::now();
        let stats = rollout(
            &mut ContextSacPolicy::new(&agent),
            &mut model,
            &st,
            &cfg,
            &bounds,
            &mut Rng::new(9),
            &mut out,
        )
        .unwrap();
        println!(
            "run {k}: {rows} × 10 rollout in {:.2} s ({} valid steps)",
            t0.elapsed().as_secs_f64(),
            stats.valid_steps
        );
    }
}

#[test]
fn bounds_from_data_widen_by_five_percent_and_to_100() {
    let t = Transitions {
        obs_dim: 2,
        act_dim: 1,
        observations: vec![0.0, -300.0, 1.0, 300.0],
        actions: vec![0.0, 0.0],
        next_observations: vec![0.5, 0.0, 0.2, 0.0],
        rewards: vec![-1.0, 3.0],
        terminals: vec![false; 2],
        timeouts: vec![false; 2],
        source_rows: vec![0, 1],
    };
    let b = RolloutBounds::from_transitions(&t);
    assert_eq!(b.state_min, [-100.0, -330.0]);
    assert_eq!(b.state_max, [100.0, 330.0]);
    assert_eq!((b.reward_min, b.reward_max), (-1.0, 3.0));
}
