//! The next-obs views, MAPLE's segmentation rules (one test each), episode splitting and the
//! normaliser, on the hopper-medium-v2 fixture and small in-memory datasets.
//!
//! Fixture episodes: rows 0..=19 (terminal at 19), 20..=44 (timeout at 44), 45..=49 (row 49
//! both terminal and timeout), 50..=59 (runs to the end).

mod common;
use common::{fixture, obs};
use maple_data::*;

fn hopper() -> Dataset {
    read_d4rl(fixture("hopper-medium-v2.hdf5"), &ReadOptions::default()).unwrap()
}

/// Rows 0..n of obs dim 1 with obs[i] = i, next obs[i] = i + 1, action[i] = i.
fn toy(n: usize, terminals: &[usize], timeouts: &[usize]) -> Dataset {
    let mut term = vec![false; n];
    let mut tout = vec![false; n];
    terminals.iter().for_each(|&i| term[i] = true);
    timeouts.iter().for_each(|&i| tout[i] = true);
    let cols = Columns {
        obs_dim: 1,
        act_dim: 1,
        observations: (0..n).map(|i| i as f32).collect(),
        actions: (0..n).map(|i| i as f32).collect(),
        rewards: vec![1.0; n],
        terminals: term,
        timeouts: tout,
        next_observations: Some((0..n).map(|i| i as f32 + 1.0).collect()),
        ..Columns::default()
    };
    Dataset::from_columns(cols, Provenance::in_memory(None)).unwrap()
}

#[test]
fn qlearning_view_uses_next_row_drops_timeouts_and_the_last_row() {
    let ds = hopper();
    let t = ds.transitions(NextObsView::QLearning).unwrap();
    // 60 rows - last row - timeout rows 44 and 49.
    assert_eq!(t.len(), 57);
    assert!(!t.source_rows.contains(&44) && !t.source_rows.contains(&49));
    assert!(!t.source_rows.contains(&59));
    // next obs = observations[i + 1], even where the file says otherwise (terminal row 19).
    let k = t.source_rows.iter().position(|&r| r == 19).unwrap();
    assert_eq!(t.next_observation(k)[0], obs(20, 0));
    assert!(t.terminals[k]);
    assert!(t.timeouts.iter().all(|x| !x));
}

#[test]
fn file_view_keeps_every_row_with_the_files_next_obs() {
    let ds = hopper();
    let t = ds.transitions(NextObsView::FileNextObs).unwrap();
    assert_eq!(t.len(), 60);
    assert_eq!(t.next_observation(19)[0], obs(19, 0) + 1000.0);
    assert_eq!(t.next_observation(44)[0], obs(44, 0) + 1000.0);
    assert!(t.timeouts[44] && t.terminals[49] && t.timeouts[49]);
}

#[test]
fn segmentation_starts_a_trajectory_after_a_terminal() {
    // Continuous observations (next obs = following obs), terminal at row 3: only the terminal
    // can split.
    let ds = toy(8, &[3], &[]);
    let traj =
        segment(ds.transitions(NextObsView::QLearning).unwrap(), SegmentOptions::reference());
    assert_eq!(traj.starts, vec![0, 4]);
    assert!(traj.end_step[3] && traj.first_step[4]);
}

#[test]
fn segmentation_starts_a_trajectory_at_an_observation_discontinuity() {
    // Hopper fixture, QLearning view: the timeout rows are gone, so the episode boundaries at
    // 44 and 49 show up only as obs[i] != next_obs[i-1].
    let ds = hopper();
    let t = ds.transitions(NextObsView::QLearning).unwrap();
    let rows = t.source_rows.clone();
    let traj = segment(t, SegmentOptions::reference());
    let start_rows: Vec<usize> = traj.starts.iter().map(|&k| rows[k]).collect();
    // 20 follows a terminal; 45 follows the dropped timeout row 44 (43's next obs is obs 44,
    // not obs 45); 50 follows the dropped row 49.
    assert_eq!(start_rows, vec![0, 20, 45, 50]);
    let ranges: Vec<_> = traj.ranges().collect();
    assert_eq!(ranges.len(), 4);
    assert_eq!(ranges[3].end, traj.transitions.len());
    // A single-dimension mismatch is enough: perturb one component of one observation.
    let mut cols = toy(6, &[], &[]).into_columns();
    cols.observations[4] += 1e-6;
    let ds = Dataset::from_columns(cols, Provenance::in_memory(None)).unwrap();
    let traj =
        segment(ds.transitions(NextObsView::FileNextObs).unwrap(), SegmentOptions::reference());
    assert_eq!(traj.starts, vec![0, 4]);
}

#[test]
fn segmentation_previous_action_is_zero_at_a_start() {
    let ds = toy(8, &[3], &[]);
    let traj =
        segment(ds.transitions(NextObsView::QLearning).unwrap(), SegmentOptions::reference());
    // last_actions[i] = actions[i - 1] inside a trajectory, 0 at starts 0 and 4.
    assert_eq!(traj.last_actions, vec![0.0, 0.0, 1.0, 2.0, 0.0, 4.0, 5.0]);
}

#[test]
fn segmentation_terminal_next_obs_is_an_explicit_option() {
    let ds = toy(8, &[3], &[]);
    let t = ds.transitions(NextObsView::QLearning).unwrap();
    assert_eq!(t.next_observation(3), &[4.0]); // the next episode's first obs
    let own = segment(t.clone(), SegmentOptions::reference());
    assert_eq!(own.transitions.next_observation(3), &[3.0], "reference: own observation");
    let keep = segment(t, SegmentOptions { terminal_next_obs: TerminalNextObs::Keep });
    assert_eq!(keep.transitions.next_observation(3), &[4.0]);
    // Non-terminal rows are untouched either way.
    assert_eq!(own.transitions.next_observation(2), &[3.0]);
}

#[test]
fn segmentation_of_the_file_view_splits_at_timeouts_too() {
    // next obs is continuous everywhere, so only the flags can split.
    let ds = toy(9, &[2], &[5]);
    let traj =
        segment(ds.transitions(NextObsView::FileNextObs).unwrap(), SegmentOptions::reference());
    assert_eq!(traj.starts, vec![0, 3, 6]);
    assert!(traj.end_step[8]);
}

#[test]
fn a_row_both_terminal_and_timeout_ends_a_terminated_episode() {
    let ds = hopper();
    let spans = ds.episode_spans();
    let got: Vec<(usize, usize, EpisodeEnd)> =
        spans.iter().map(|s| (s.rows.start, s.rows.end, s.end)).collect();
    assert_eq!(
        got,
        vec![
            (0, 20, EpisodeEnd::Terminated),
            (20, 45, EpisodeEnd::Truncated),
            (45, 50, EpisodeEnd::Terminated), // row 49 is both: terminal wins
            (50, 60, EpisodeEnd::Unfinished),
        ]
    );
    let eps = ds.episodes();
    assert!(eps[0].terminated() && !eps[0].truncated());
    assert!(eps[1].truncated() && !eps[1].terminated());
    assert_eq!(eps[2].len(), 5);
    assert_eq!(eps[2].observations[0], obs(45, 0));
    let expected: f64 = (45..50).map(|i| i as f64 / 2.0).sum();
    assert_eq!(eps[2].episode_return(), expected);
    assert_eq!(eps[2].next_observations.as_ref().unwrap().len(), 5 * 11);
}

#[test]
fn normaliser_fit_transform_inverse_and_serde() {
    // Column 0: mean 2, population std 1; column 1 constant (std 0 -> 1).
    let data = vec![1.0f32, 5.0, 3.0, 5.0, 1.0, 5.0, 3.0, 5.0];
    let n = Normalizer::fit(&data, 2).unwrap();
    assert_eq!(n.mean, vec![2.0, 5.0]);
    assert_eq!(n.std, vec![1.0, 1.0]);
    let mut x = data.clone();
    n.transform(&mut x).unwrap();
    assert_eq!(x, vec![-1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0]);
    n.inverse(&mut x).unwrap();
    assert_eq!(x, data);
    let json = serde_json::to_string(&n).unwrap();
    let back: Normalizer = serde_json::from_str(&json).unwrap();
    assert_eq!(back, n);
    // A near-constant column (std < 1e-12) is treated as constant.
    let tiny = Normalizer::fit(&[1.0, 1.0, 1.0], 1).unwrap();
    assert_eq!(tiny.std, vec![1.0]);
    assert!(matches!(Normalizer::fit(&[], 3), Err(NormalizerError::Empty { .. })));
    assert!(matches!(n.transform(&mut [1.0; 3]), Err(NormalizerError::Width { .. })));
}

#[test]
fn normaliser_on_real_columns_gives_zero_mean_unit_std() {
    let ds = hopper();
    let n = Normalizer::fit(ds.observations(), ds.obs_dim()).unwrap();
    let mut x = ds.observations().to_vec();
    n.transform(&mut x).unwrap();
    let again = Normalizer::fit(&x, ds.obs_dim()).unwrap();
    for (m, s) in again.mean.iter().zip(&again.std) {
        assert!(m.abs() < 1e-5 && (s - 1.0).abs() < 1e-5, "{m} {s}");
    }
}
