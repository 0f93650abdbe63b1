//! The windows of rollouts longer than the window: the last window's padding, and the
//! windows that begin after their trajectory ended dropped.

use maple_data::SequenceBatch;

/// The columns `H..⌈H/W⌉·W` of each start's last window: masked padding, as a terminated row's
/// columns are (its last state as `s` and `s′`, action 0, reward 0, `valid = 0`).
pub(super) fn pad_last_windows(
    out: &mut SequenceBatch,
    n: usize,
    h: usize,
    nw: usize,
    obs: &[f32],
    last: &[f32],
    last_r: &[f32],
) {
    let (w, s, a) = (out.dims.horizon, out.dims.obs_dim, out.dims.act_dim);
    for r in 0..n {
        for i in h..nw * w {
            let col = (r * nw + i / w) * w + i % w;
            out.observations[col * s..(col + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
            out.next_observations[col * s..(col + 1) * s].copy_from_slice(&obs[r * s..(r + 1) * s]);
            out.actions[col * a..(col + 1) * a].fill(0.0);
            out.last_actions[col * a..(col + 1) * a].copy_from_slice(&last[r * a..(r + 1) * a]);
            out.rewards[col] = 0.0;
            out.last_rewards[col] = last_r[r];
            out.terminals[col] = 0.0;
            out.valid[col] = 0.0;
        }
    }
}

/// Moves the windows among the first `rows` of `out` whose first column is valid to the front,
/// in order, and returns their count (a window that begins after its trajectory terminated
/// holds no step).
pub(super) fn keep_started_windows(out: &mut SequenceBatch, rows: usize) -> usize {
    let (w, s, a, d) = (out.dims.horizon, out.dims.obs_dim, out.dims.act_dim, out.dims.hidden);
    let mut kept = 0;
    for row in 0..rows {
        if out.valid[row * w] == 0.0 {
            continue;
        }
        if kept != row {
            let mv = |v: &mut Vec<f32>, width: usize| {
                v.copy_within(row * width..(row + 1) * width, kept * width);
            };
            mv(&mut out.observations, w * s);
            mv(&mut out.actions, w * a);
            mv(&mut out.last_actions, w * a);
            mv(&mut out.rewards, w);
            mv(&mut out.last_rewards, w);
            mv(&mut out.terminals, w);
            mv(&mut out.valid, w);
            mv(&mut out.next_observations, w * s);
            mv(&mut out.policy_hidden, d);
            mv(&mut out.value_hidden, d);
        }
        kept += 1;
    }
    kept
}
