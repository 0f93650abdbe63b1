use super::deployment::{HiddenScale, replace_hidden};
use super::model::{agent_dims, experiment_in, mean_separation_at};
use super::*;
use crate::env::{EnvConfig, EvalEnvs};
use crate::rollout::{RolloutBounds, RolloutModel};
use maple_agents::context_sac::ContextSac;
use maple_agents::context_sac::ContextSacConfig;
use maple_core::Rng;
use maple_data::RolloutStarts;
use maple_data::Transitions;
use maple_data::{SegmentOptions, segment};
use maple_dynamics::Ensemble;
use maple_dynamics::{DynamicsConfig, Silent, TrainingData, fit};
use maple_env::Task;
use maple_env::probe::DriftConfig;
use maple_env::termination::Variant;

/// `n` transitions (S = 2, A = 1) of `s′ = 0.9·s + (0.3, −0.2)·a`, a new trajectory (a
/// fresh random state, so `segment` cuts there) every 7 steps.
fn transitions(n: usize) -> Transitions {
    let mut rng = Rng::new(0);
    let (mut obs, mut actions, mut next) = (vec![], vec![], vec![]);
    let mut x = [0.0f32; 2];
    for i in 0..n {
        if i % 7 == 0 {
            x = [rng.normal(), rng.normal()];
        }
        let u = rng.uniform_range(-1.0, 1.0);
        let y = [0.9 * x[0] + 0.3 * u, 0.9 * x[1] - 0.2 * u];
        obs.extend_from_slice(&x);
        actions.push(u);
        next.extend_from_slice(&y);
        x = y;
    }
    Transitions {
        obs_dim: 2,
        act_dim: 1,
        rewards: obs.iter().step_by(2).copied().collect(),
        observations: obs,
        actions,
        next_observations: next,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    }
}

/// A tiny 3-member ensemble fitted on `t`.
fn ensemble(t: &Transitions) -> Ensemble {
    let dcfg = DynamicsConfig {
        members: 3,
        elites: 2,
        hidden_units: 8,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        max_epochs: Some(2),
        ..DynamicsConfig::default()
    };
    fit(&TrainingData::from_transitions(t, false).unwrap(), &dcfg, &mut Silent).unwrap().0
}

/// An untrained context agent for S = 2, A = 1 (GRU 4, H = 3).
fn agent() -> ContextSac {
    agent_reading_reward(false)
}

/// [`agent`], its extractors reading the previous reward or not.
fn agent_reading_reward(reward_input: bool) -> ContextSac {
    let mut c = ContextSacConfig::new(2, 1);
    c.reward_input = reward_input;
    c.rnn_hidden = 4;
    c.actor_hidden = vec![8];
    c.critic_hidden = vec![8];
    c.horizon = 3;
    ContextSac::new(c, &mut Rng::new(1)).unwrap()
}

/// The drift probe of S = 2, A = 1 with `steps`-step episodes.
fn drift(steps: usize) -> Box<dyn EvalEnvs> {
    let c = DriftConfig { max_episode_steps: steps, ..DriftConfig::new(2, 1) };
    EnvConfig::Drift(c).build(1).unwrap()
}

/// `s′ = s`, reward and penalty 0: a model in which nothing moves.
struct Still;
impl RolloutModel for Still {
    fn elites(&self) -> &[usize] {
        &[0, 1]
    }
    fn step(
        &mut self,
        obs: &[f32],
        _act: &[f32],
        _members: &[usize],
        _rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError> {
        next_obs.copy_from_slice(obs);
        reward.fill(0.0);
        penalty.fill(0.0);
        Ok(())
    }
}

#[test]
fn the_reference_model_experiment_is_bitwise_repeatable_and_independent_of_the_rng() {
    let t = transitions(280);
    let (ens, agent) = (ensemble(&t), agent());
    let traj = segment(t.clone(), SegmentOptions::reference());
    let steps: Vec<usize> = (0..40).map(|i| (i * 13) % 280).collect();
    let starts = dataset_starts(&agent, &traj, &steps).unwrap();
    let bounds = RolloutBounds::from_transitions(&t);
    let run = |mode, seed| {
        let set = ModelExperimentSettings::new(
            mode,
            4,
            vec![0, 1, 2],
            Statistic::L1,
            Variant::MapleOfficial,
        );
        let m = model_experiment(
            &agent,
            &ens,
            Task::HalfCheetah,
            &starts,
            &bounds,
            &set,
            &Rng::new(seed),
        );
        m.unwrap()
    };
    let reference = run(Mode::Reference, 0);
    assert!(reference.deterministic && reference.sampling == ModelSampling::Mean);
    // Debug prints NaN alike, so the comparison is of every bit that is printed.
    let bits = |m: &ModelExperiment| format!("{m:?}");
    assert_eq!(bits(&run(Mode::Reference, 0)), bits(&reference));
    assert_eq!(bits(&run(Mode::Reference, 7)), bits(&reference), "no draw is made");
    // Sampled acting and sampling the members do depend on the stream.
    assert_ne!(bits(&run(Mode::Fresh, 0)), bits(&run(Mode::Fresh, 7)));
    // Every member starts from the same context; their dynamics then part them.
    let (c0, c1) = (&reference.curves[0], &reference.curves[1]);
    assert_eq!(c0.mean[0], c1.mean[0]);
    assert_ne!(c0.mean[3], c1.mean[3]);
    assert_eq!(c0.rows, [40; 4]);
}

#[test]
fn dataset_starts_carry_the_gru_state_run_along_the_trajectory_from_zeros() {
    // MAPLE's extractor input (s, a_{t−1}), then VariBAD's (s, a_{t−1}, r_{t−1}).
    for reward_input in [false, true] {
        starts_by_hand(reward_input);
    }
}

fn starts_by_hand(reward_input: bool) {
    let t = transitions(30);
    let traj = segment(t.clone(), SegmentOptions::reference());
    assert_eq!(traj.count(), 5, "trajectories of 7 steps, longer than the agent's H = 3");
    let agent = agent_reading_reward(reward_input);
    let steps: Vec<usize> = (0..30).rev().collect();
    let st = dataset_starts(&agent, &traj, &steps).unwrap();
    let d = 4;
    let mut sc = agent.act_scratch(1);
    let (mut act, mut h_next) = ([0.0f32; 1], vec![0.0f32; d]);
    for range in traj.ranges() {
        // By hand: the GRU from zeros on the data's (s_k, a_{k−1}[, r_{k−1}]), deterministic
        // acting.
        let (mut h, mut last, mut last_r) = (vec![0.0f32; d], [0.0f32; 1], [0.0f32]);
        for i in range {
            let r = 29 - i;
            assert_eq!(st.steps[r], i);
            assert_eq!(st.observations[2 * r..2 * r + 2], *t.observation(i));
            assert_eq!(st.last_actions[r..r + 1], last, "step {i}");
            assert_eq!(st.last_rewards[r], last_r[0], "step {i}");
            let got = &st.policy_hidden[r * d..(r + 1) * d];
            let close = got.iter().zip(&h).all(|(x, y)| (x - y).abs() <= 1e-5);
            assert!(close, "step {i}: stored {got:?}, by hand {h:?}");
            let mut unused = Rng::new(0);
            let o = t.observation(i);
            let (l, lr) = (&last, &last_r);
            agent.act_into(o, l, lr, &h, 1, true, &mut unused, &mut sc, &mut act, &mut h_next);
            h.copy_from_slice(&h_next);
            last.copy_from_slice(t.action(i));
            last_r[0] = t.rewards[i];
        }
    }
    // Past a trajectory's first step the state is not zero, so the comparison bites.
    assert!(st.policy_hidden[(29 - 3) * d..(30 - 3) * d].iter().all(|&x| x != 0.0));
    // The fresh starts: the same states, a zero context.
    let f = fresh_starts(&agent, &t, &steps).unwrap();
    assert_eq!(f.observations, st.observations);
    assert!(f.policy_hidden.iter().chain(&f.last_actions).all(|&x| x == 0.0));
    let e = dataset_starts(&agent, &traj, &[30]).unwrap_err();
    assert!(matches!(e, ContextError::Setting { field: "steps", .. }), "{e}");
    assert!(fresh_starts(&agent, &t, &[30]).is_err());
}

#[test]
fn the_model_experiment_ends_rollouts_by_the_rule_it_is_given() {
    // An upright hopper at height 150 in a model where nothing moves: the official rule
    // ends it at once (every s′ < 100), MOPO's keeps it (its bound leaves the height out),
    // the paper's ends it (every s′ in (−100, 100)).
    let agent = agent();
    let mut starts = RolloutStarts::new(agent_dims(&agent, 1), 5);
    starts.observations.chunks_exact_mut(2).for_each(|s| s.copy_from_slice(&[150.0, 0.0]));
    let bounds = RolloutBounds::unbounded(2, -1.0, 1.0);
    let run = |termination| {
        let set =
            ModelExperimentSettings::new(Mode::Fresh, 4, vec![0, 1], Statistic::L1, termination);
        let r = Rng::new(0);
        experiment_in(&agent, &mut Still, Task::Hopper, &starts, &bounds, &set, &r).unwrap()
    };
    let official = run(Variant::MapleOfficial);
    assert_eq!(official.termination, Variant::MapleOfficial);
    assert_eq!(official.curves[0].rows, [5], "terminated after the first step");
    assert_eq!(run(Variant::Mopo).curves[1].rows, [5; 4]);
    assert_eq!(run(Variant::Paper).curves[1].rows, [5]);
}

#[test]
fn a_constant_disturbance_sets_every_unit_and_the_reference_zeroes_the_last_action() {
    let mut h = vec![0.3, -1.2, 0.0, 5.0];
    let (scale, mut noise) = (HiddenScale::default(), Rng::new(0));
    replace_hidden(DisturbKind::Constant(REFERENCE_DISTURB_VALUE), &mut h, &scale, &mut noise);
    assert_eq!(h, [-4.0; 4]);
    replace_hidden(DisturbKind::Zeros, &mut h, &scale, &mut noise);
    assert_eq!(h, [0.0; 4]);
    let reference = Mode::Reference.disturbance();
    assert_eq!(reference.at, [201, 401, 601], "after the action of 200, 400, 600");
    assert_eq!(reference.kind, DisturbKind::Constant(-4.0));
    assert!(reference.zero_last_action);
    let fresh = Mode::Fresh.disturbance();
    assert_eq!(
        (fresh.at, fresh.kind, fresh.zero_last_action),
        (vec![200, 400, 600], DisturbKind::Zeros, false)
    );
    // In an episode: the same as undisturbed before step 10, not from it on; zeroing the
    // previous action too changes step 10's context again.
    let (agent, mut env, rng) = (agent(), drift(30), Rng::new(2));
    let mut trace = |d: &Disturbance| {
        deployment_trace(&agent, env.as_mut(), &trace_settings(30, d, Statistic::L1, "x"), &rng)
            .unwrap()
            .y
    };
    let clean = trace(&Disturbance::default());
    let minus4 =
        Disturbance { at: vec![10], kind: DisturbKind::Constant(-4.0), zero_last_action: false };
    let state_only = trace(&minus4);
    let both = trace(&Disturbance { zero_last_action: true, ..minus4 });
    assert_eq!((clean.len(), state_only[..10].to_vec()), (30, clean[..10].to_vec()));
    assert_ne!(state_only[10], clean[10]);
    assert_eq!(both[..10], clean[..10]);
    assert_ne!(both[10], state_only[10]);
}

#[test]
fn the_mean_of_episodes_is_the_mean_of_single_traces_over_the_live_ones() {
    let (agent, mut env, rng) = (agent(), drift(25), Rng::new(3));
    let none = Disturbance::default();
    let l1 = Statistic::L1;
    let eps =
        deployment_episodes(&agent, env.as_mut(), &trace_settings(25, &none, l1, "n"), 20, &rng)
            .unwrap();
    assert_eq!(eps.len(), 20);
    // Episode 0 is the single trace of `rng`, episode e ≥ 1 that of `rng.fork(e + 1)`.
    let mut single =
        |r: &Rng| deployment_trace(&agent, env.as_mut(), &trace_settings(25, &none, l1, "n"), r);
    assert_eq!(eps[0], single(&rng).unwrap());
    assert_eq!(eps[7], single(&rng.fork(8)).unwrap());
    assert_ne!(eps[0].y, eps[1].y, "each episode resets from its own stream");
    let m = mean_trace(&eps, "nominal");
    assert_eq!((m.episodes, m.live.clone(), m.lengths.clone()), (20, vec![20; 25], vec![25; 20]));
    for k in 0..25 {
        let mean = |f: &dyn Fn(&Trace) -> f64| eps.iter().map(f).sum::<f64>() / 20.0;
        assert!((m.y[k] - mean(&|t| t.y[k])).abs() < 1e-12);
        assert!((m.rewards[k] - mean(&|t| t.rewards[k])).abs() < 1e-12);
    }
    assert_eq!(m.returns[3], eps[3].rewards.iter().sum::<f64>());
    // One trace is its own mean.
    let one = mean_trace(&eps[..1], "one");
    assert_eq!((&one.y, &one.z, &one.live), (&eps[0].y, &eps[0].z, &vec![1; 25]));
    // Ragged episodes: each step's mean is over the episodes still running.
    let tr = |y: Vec<f64>, terminated, disturbed_at| Trace {
        label: "t".into(),
        rewards: y.iter().map(|v| 2.0 * v).collect(),
        z: y.iter().map(|&v| v as f32).collect(),
        y,
        disturbed_at,
        terminated,
    };
    let m =
        mean_trace(&[tr(vec![1.0, 2.0, 3.0], false, vec![1]), tr(vec![5.0], true, vec![])], "r");
    assert_eq!(
        (m.y, m.rewards, m.z),
        (vec![3.0, 2.0, 3.0], vec![6.0, 4.0, 6.0], vec![3.0, 2.0, 3.0])
    );
    assert_eq!((m.live, m.lengths, m.returns), (vec![2, 1, 1], vec![3, 1], vec![12.0, 10.0]));
    assert_eq!((m.terminated, m.disturbed_at), (1, vec![1]));
    let e = deployment_episodes(&agent, env.as_mut(), &trace_settings(25, &none, l1, "n"), 0, &rng);
    assert!(matches!(e, Err(ContextError::Setting { field: "episodes", .. })));
}

#[test]
fn the_statistics_of_a_known_vector() {
    let z = [0.5, -0.25, 0.0, 1.0];
    assert_eq!(Statistic::L1.of(&z), 1.75);
    assert_eq!(Statistic::MeanAbs.of(&z), 1.75 / 4.0);
}

#[test]
fn separability_is_zero_for_equal_groups_and_grows_with_their_distance() {
    // Two groups of 2-d points with the same spread: (±1, 0) around their centres.
    let at = |cx: f32| vec![cx - 1.0, 0.0, cx + 1.0, 0.0];
    let (a, b) = (at(0.0), at(0.0));
    assert_eq!(separability(&[&a, &b], 2), 0.0);
    // Centres 0 and 4: between = 2·2·(2)² = 16, within = 4·1 = 4 → 4.
    let b = at(4.0);
    assert!((separability(&[&a, &b], 2) - 4.0).abs() < 1e-12);
    // An empty group is left out; one group alone is not comparable.
    assert!((separability(&[&a, &[], &b], 2) - 4.0).abs() < 1e-12);
    assert!(separability(&[&a], 2).is_nan());
    // Points at different places: infinitely separable.
    assert_eq!(separability(&[&[1.0, 1.0], &[2.0, 2.0]], 2), f64::INFINITY);
}

#[test]
fn separable_after_is_the_start_of_the_last_run_above_the_threshold() {
    let mut m = ModelExperiment {
        statistic: Statistic::L1,
        states: 1,
        horizon: 6,
        termination: Variant::MapleOfficial,
        deterministic: false,
        sampling: ModelSampling::Sample,
        curves: vec![],
        separability: vec![0.1, 1.5, 0.5, 1.2, 2.0, 3.0],
        mean_separation: vec![0.0, f64::NAN, 4.0],
    };
    assert_eq!(m.curves_apart_after(3.0), Some(2));
    assert_eq!(m.separable_after(1.0), Some(3));
    m.separability[5] = 0.2;
    assert_eq!(m.separable_after(1.0), None);
}

#[test]
fn mean_separation_is_the_spread_of_the_means_in_standard_errors() {
    let c = |member, mean, std, rows| MemberCurve {
        member,
        mean: vec![mean],
        std: vec![std],
        rows: vec![rows],
    };
    // Means 1 and 3 (spread 1), std 2 over 4 rows each (s.e. 1): 1 standard error.
    assert!((mean_separation_at(&[c(0, 1.0, 2.0, 4), c(1, 3.0, 2.0, 4)], 0) - 1.0).abs() < 1e-12);
    // A member without live rows is left out.
    assert!(mean_separation_at(&[c(0, 1.0, 2.0, 4), c(1, 3.0, 2.0, 0)], 0).is_nan());
}

#[test]
fn recovery_counts_steps_back_beside_the_undisturbed_episode() {
    // tol = 0.05·(2 − 1) + 0.01·1.425 before t = 4; the disturbed trace is off at 4 and 5.
    let reference = [1.0, 2.0, 1.5, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7];
    let mut y = reference;
    (y[4], y[5]) = (5.0, 3.0);
    assert_eq!(recovery_steps(&y, &reference, 4, 4, 3, None), Some(2));
    // A hold longer than what is left: never back.
    assert_eq!(recovery_steps(&y, &reference, 4, 4, 4, None), None);
    // The next disturbance comes before the hold completes.
    assert_eq!(recovery_steps(&y, &reference, 4, 4, 3, Some(8)), None);
    // Never left: 0; no history: None; a shorter reference ends the search.
    assert_eq!(recovery_steps(&reference, &reference, 3, 3, 2, None), Some(0));
    assert_eq!(recovery_steps(&reference, &reference, 0, 3, 2, None), None);
    assert_eq!(recovery_steps(&y, &reference[..6], 4, 4, 2, None), None);
    // A drifting context: back beside the reference even though it left the level before.
    let drift: Vec<f64> = (0..12).map(|k| 10.0 - 0.5 * k as f64).collect();
    let mut d = drift.clone();
    d[6] = 0.0;
    assert_eq!(recovery_steps(&d, &drift, 6, 6, 3, None), Some(1));
}

fn trace_settings<'a>(
    steps: usize,
    disturb: &'a Disturbance,
    statistic: Statistic,
    label: &'a str,
) -> TraceSettings<'a> {
    TraceSettings { steps, disturb, statistic, label }
}
