//! The data a fit trains on: inputs and targets built from transitions (NaN/inf rows refused
//! or dropped), the holdout split, the input scaler fitted on the training split, and the
//! members' bootstrap samples.

use maple_core::Rng;
use maple_data::{Normalizer, Transitions};

use crate::config::DynamicsConfig;
use crate::error::{DynamicsError, Result};

/// Model inputs and targets built from transitions: `x = [s, a]`, `y = [r, s′ − s]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingData {
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// `[N, S + A]` raw (not standardised) inputs.
    pub inputs: Vec<f32>,
    /// `[N, 1 + S]` targets: reward, then `s′ − s`.
    pub targets: Vec<f32>,
    /// Transitions dropped because they held NaN/inf (only with `drop_nonfinite`).
    pub dropped_nonfinite: usize,
    /// `[N]` index in the given transitions of each kept row.
    pub source: Vec<usize>,
}

impl TrainingData {
    /// Rows N.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// Whether N = 0.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// Builds inputs and targets, checking every column's shape and every value's finiteness.
    /// Rows with NaN/inf fail with [`DynamicsError::NonFinite`] (counts per column) unless
    /// `drop_nonfinite`, which drops them and records how many.
    pub fn from_transitions(t: &Transitions, drop_nonfinite: bool) -> Result<Self> {
        check_shapes(t)?;
        let scan = FiniteScan::of(t);
        if scan.rows > 0 && !drop_nonfinite {
            return Err(scan.error(t.rewards.len()));
        }
        let (inputs, targets) = model_rows(t, &scan.keep);
        Ok(TrainingData {
            obs_dim: t.obs_dim,
            act_dim: t.act_dim,
            inputs,
            targets,
            dropped_nonfinite: scan.rows,
            source: scan.keep,
        })
    }
}

/// Checks the widths (both > 0) and the column lengths against the row count.
fn check_shapes(t: &Transitions) -> Result<()> {
    let (s, a, m) = (t.obs_dim, t.act_dim, t.rewards.len());
    let shape = |what: &str, expected: usize, found: usize| DynamicsError::Shape {
        what: what.into(),
        expected: format!("{expected} values ([{m}, ·])"),
        found: format!("{found} values"),
    };
    if s == 0 || a == 0 {
        return Err(DynamicsError::Shape {
            what: "transitions".into(),
            expected: "obs_dim > 0 and act_dim > 0".into(),
            found: format!("obs_dim {s}, act_dim {a}"),
        });
    }
    if t.observations.len() != m * s {
        return Err(shape("observations", m * s, t.observations.len()));
    }
    if t.next_observations.len() != m * s {
        return Err(shape("next_observations", m * s, t.next_observations.len()));
    }
    if t.actions.len() != m * a {
        return Err(shape("actions", m * a, t.actions.len()));
    }
    Ok(())
}

/// Which transitions hold NaN/inf: counts per column, and the rows free of them.
struct FiniteScan {
    /// Rows with a non-finite observation.
    observations: usize,
    /// Rows with a non-finite action.
    actions: usize,
    /// Rows with a non-finite reward.
    rewards: usize,
    /// Rows with a non-finite next observation.
    next_observations: usize,
    /// Rows with any.
    rows: usize,
    /// The first such row.
    first_row: Option<usize>,
    /// The rows without any, in order.
    keep: Vec<usize>,
}

impl FiniteScan {
    /// Scans every transition of `t`.
    fn of(t: &Transitions) -> FiniteScan {
        let m = t.rewards.len();
        let bad = |v: &[f32]| v.iter().any(|x| !x.is_finite());
        let (mut n_obs, mut n_act, mut n_rew, mut n_next, mut rows) = (0, 0, 0, 0, 0);
        let mut first = None;
        let mut keep = Vec::with_capacity(m);
        for i in 0..m {
            let (bo, ba) = (bad(t.observation(i)), bad(t.action(i)));
            let (br, bn) = (!t.rewards[i].is_finite(), bad(t.next_observation(i)));
            n_obs += bo as usize;
            n_act += ba as usize;
            n_rew += br as usize;
            n_next += bn as usize;
            if bo || ba || br || bn {
                rows += 1;
                first.get_or_insert(i);
            } else {
                keep.push(i);
            }
        }
        FiniteScan {
            observations: n_obs,
            actions: n_act,
            rewards: n_rew,
            next_observations: n_next,
            rows,
            first_row: first,
            keep,
        }
    }

    /// The error refusing the non-finite rows among `total`.
    fn error(&self, total: usize) -> DynamicsError {
        DynamicsError::NonFinite {
            rows: self.rows,
            total,
            observations: self.observations,
            actions: self.actions,
            rewards: self.rewards,
            next_observations: self.next_observations,
            first_row: self.first_row.unwrap_or(0),
        }
    }
}

/// The `keep` rows' inputs `[s, a]` and targets `[r, s′ − s]`.
fn model_rows(t: &Transitions, keep: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let (i_dim, o_dim) = (t.obs_dim + t.act_dim, 1 + t.obs_dim);
    let mut inputs = Vec::with_capacity(keep.len() * i_dim);
    let mut targets = Vec::with_capacity(keep.len() * o_dim);
    for &i in keep {
        inputs.extend_from_slice(t.observation(i));
        inputs.extend_from_slice(t.action(i));
        targets.push(t.rewards[i]);
        targets.extend(t.next_observation(i).iter().zip(t.observation(i)).map(|(n, o)| n - o));
    }
    (inputs, targets)
}

/// A row index of the training data (`u32`: half the memory of `usize` per bootstrap entry, so
/// a 2M-row, 20-member bootstrap takes 160 MB).
pub type Index = u32;

/// The holdout split of a fit and its standardised inputs: rows permuted by stream 0 of the
/// fit's seed, the first `holdout` rows held out, the scaler fitted on the training rows only
/// (the reference: after the split).
pub(crate) struct Split {
    /// The holdout rows' indices into the data.
    pub hold: Vec<usize>,
    /// Training rows.
    pub n_train: usize,
    /// `[n_train, S + A]` standardised training inputs.
    pub x_train: Vec<f32>,
    /// `[n_train, 1 + S]` training targets.
    pub y_train: Vec<f32>,
    /// `[h, S + A]` standardised holdout inputs.
    pub x_hold: Vec<f32>,
    /// `[h, 1 + S]` holdout targets.
    pub y_hold: Vec<f32>,
    /// The input scaler.
    pub scaler: Normalizer,
}

impl Split {
    /// Splits `data` as `cfg` says, drawing the permutation from `root.fork(0)`.
    pub fn new(data: &TrainingData, cfg: &DynamicsConfig, root: &Rng) -> Result<Split> {
        let (i_dim, o_dim) = (data.obs_dim + data.act_dim, 1 + data.obs_dim);
        let n = data.len();
        let h = cfg.holdout_size(n);
        if h == 0 || h >= n {
            return Err(DynamicsError::TooSmall { rows: n, holdout: h.max(1), min_train: 1 });
        }
        if n > Index::MAX as usize {
            return Err(DynamicsError::Shape {
                what: "training data".into(),
                expected: format!("at most {} rows", Index::MAX),
                found: format!("{n} rows"),
            });
        }
        let mut perm: Vec<usize> = (0..n).collect();
        root.fork(0).shuffle(&mut perm);
        let (hold, train) = perm.split_at(h);
        let mut x_train = gather(train, &data.inputs, i_dim);
        let y_train = gather(train, &data.targets, o_dim);
        let mut x_hold = gather(hold, &data.inputs, i_dim);
        let y_hold = gather(hold, &data.targets, o_dim);
        let scaler = Normalizer::fit(&x_train, i_dim).map_err(|e| DynamicsError::Shape {
            what: "scaler inputs".into(),
            expected: format!("rows of width {i_dim}"),
            found: e.to_string(),
        })?;
        // Width checked by the fit just above; these cannot fail.
        let _ = scaler.transform(&mut x_train);
        let _ = scaler.transform(&mut x_hold);
        let n_train = train.len();
        Ok(Split { hold: hold.to_vec(), n_train, x_train, y_train, x_hold, y_hold, scaler })
    }
}

/// The rows `rows` of `src` (`[·, d]`), in that order.
fn gather(rows: &[usize], src: &[f32], d: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * d);
    for &r in rows {
        out.extend_from_slice(&src[r * d..(r + 1) * d]);
    }
    out
}

/// Each member's bootstrap sample: `n_train` indices drawn with replacement from its own
/// generator, members in order.
pub(crate) fn bootstrap(rngs: &mut [Rng], n_train: usize) -> Vec<Vec<Index>> {
    rngs.iter_mut().map(|r| (0..n_train).map(|_| r.below(n_train) as Index).collect()).collect()
}
