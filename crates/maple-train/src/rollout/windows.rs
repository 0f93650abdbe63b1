//! The windows of rollouts longer than the window: the last window's padding, and the
//! windows that begin after their trajectory ended dropped.

use maple_data::{RolloutStarts, SequenceBatch};

use super::RolloutStats;
use super::step::{RowStep, Rows};

/// How a rollout's steps map onto `out`'s windows: `n` starts, `nw` windows of `w` columns each.
#[derive(Clone, Copy)]
pub(super) struct WindowLayout {
    pub(super) n: usize,
    pub(super) w: usize,
    pub(super) nw: usize,
}

impl WindowLayout {
    /// Start `r`, step `i` → its column in `out`.
    #[inline]
    pub(super) fn column(self, r: usize, i: usize) -> usize {
        (r * self.nw + i / self.w) * self.w + i % self.w
    }
}

/// Step `i` begins a window in every start's rows: both extractors' states before its first
/// step (the value extractor's own when it is tracked, else the starts').
pub(super) fn open_windows(
    out: &mut SequenceBatch,
    layout: WindowLayout,
    i: usize,
    rows: &Rows,
    starts: &RolloutStarts,
    value_tracked: bool,
) {
    let d = out.dims.hidden;
    let v_from = if value_tracked { &rows.vhid } else { &starts.value_hidden };
    for r in 0..layout.n {
        let row = r * layout.nw + i / layout.w;
        out.policy_hidden[row * d..(row + 1) * d].copy_from_slice(&rows.hid[r * d..(r + 1) * d]);
        out.value_hidden[row * d..(row + 1) * d].copy_from_slice(&v_from[r * d..(r + 1) * d]);
    }
}

/// Stores row `r`'s step (its finished prediction `row`) in column `col`; a valid step also
/// becomes the row's previous reward, counts in `st` and ends the row when it terminated.
pub(super) fn store_step(
    out: &mut SequenceBatch,
    col: usize,
    rows: &mut Rows,
    r: usize,
    row: &RowStep,
    st: &mut RolloutStats,
) {
    let (s, a) = (out.dims.obs_dim, out.dims.act_dim);
    let valid = rows.alive[r];
    out.observations[col * s..(col + 1) * s].copy_from_slice(&rows.obs[r * s..(r + 1) * s]);
    out.actions[col * a..(col + 1) * a].copy_from_slice(&rows.act[r * a..(r + 1) * a]);
    out.last_actions[col * a..(col + 1) * a].copy_from_slice(&rows.last[r * a..(r + 1) * a]);
    out.next_observations[col * s..(col + 1) * s].copy_from_slice(&rows.next[r * s..(r + 1) * s]);
    out.rewards[col] = row.penalised;
    out.last_rewards[col] = rows.last_r[r];
    out.terminals[col] = if valid && row.done { 1.0 } else { 0.0 };
    out.valid[col] = if valid { 1.0 } else { 0.0 };
    if valid {
        rows.last_r[r] = row.penalised;
        st.add(row, rows.rew[r]);
        rows.alive[r] = !row.done;
    }
}

/// The columns `H..⌈H/W⌉·W` of each start's last window: masked padding, as a terminated row's
/// columns are (its last state as `s` and `s′`, action 0, reward 0, `valid = 0`).
pub(super) fn pad_last_windows(
    out: &mut SequenceBatch,
    layout: WindowLayout,
    h: usize,
    rows: &Rows,
) {
    let (s, a) = (out.dims.obs_dim, out.dims.act_dim);
    let (obs, last, last_r) = (&rows.obs, &rows.last, &rows.last_r);
    for r in 0..layout.n {
        for i in h..layout.nw * layout.w {
            let col = layout.column(r, i);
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
