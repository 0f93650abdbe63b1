//! The rollout engine's view of the dynamics: a stochastic model with a penalty, and the
//! fitted ensemble as one.

use maple_core::Rng;
use maple_dynamics::{Ensemble, MemberSet, Penalty, Prediction};
use serde::{Deserialize, Serialize};

use super::RolloutError;

/// A stochastic dynamics model for rollouts (the ensemble, or an exact model in tests).
pub trait RolloutModel {
    /// The members a trajectory may be assigned to (the elites), as indices accepted by
    /// [`RolloutModel::step`].
    fn elites(&self) -> &[usize];
    /// For `n = members.len()` rows: sample `(reward[n], next_obs[n, S])` from member
    /// `members[r]` for row `r` given `obs[n, S]`, `act[n, A]`, and write the (unclipped)
    /// penalty `U(s, a)` into `penalty[n]`.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError>;
}

/// What [`EnsembleModel`] reads off a row's member.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelSampling {
    /// One Gaussian sample `μ + σ·ε` (training rollouts, both references).
    #[default]
    Sample,
    /// The member's mean `μ`, no noise and no random draws (the official code's `vis`
    /// analysis, Appendix F.5).
    Mean,
}

/// [`RolloutModel`] for the fitted ensemble: every member on every row
/// ([`Ensemble::predict_into`], the blocked fast path, into reused buffers) — only the elites
/// when the penalty is over the elites ([`Ensemble::predict_members_into`]) — one Gaussian
/// sample per row from its member (or its mean: [`EnsembleModel::with_sampling`]), and the
/// configured [`Penalty`].
pub struct EnsembleModel<'a> {
    ensemble: &'a Ensemble,
    penalty: Penalty,
    sampling: ModelSampling,
    pred: Prediction,
    /// The members one step predicts, and the per-member flags that build it (reused).
    needed: Vec<usize>,
    wanted: Vec<bool>,
}

impl<'a> EnsembleModel<'a> {
    /// Wraps `ensemble` with penalty `penalty`, sampling each row's member.
    pub fn new(ensemble: &'a Ensemble, penalty: Penalty) -> Self {
        EnsembleModel {
            ensemble,
            penalty,
            sampling: ModelSampling::Sample,
            pred: Prediction::default(),
            needed: Vec::new(),
            wanted: Vec::new(),
        }
    }

    /// The same model reading `sampling` off each row's member.
    pub fn with_sampling(self, sampling: ModelSampling) -> Self {
        EnsembleModel { sampling, ..self }
    }
}

impl RolloutModel for EnsembleModel<'_> {
    fn elites(&self) -> &[usize] {
        self.ensemble.elites()
    }

    fn step(
        &mut self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
        penalty: &mut [f32],
    ) -> Result<(), RolloutError> {
        let n = members.len();
        // Trajectories are assigned elites; a penalty over the elites then needs no other member.
        let elites_only = matches!(
            self.penalty,
            Penalty::MaxStdNorm { members: MemberSet::Elites }
                | Penalty::Disagreement { members: MemberSet::Elites }
                | Penalty::EnsembleStd { members: MemberSet::Elites }
        );
        if elites_only {
            // The elites, and any other member a row was given (`RolloutStarts::members`).
            let k = self.ensemble.members();
            self.wanted.clear();
            self.wanted.resize(k, false);
            let mut outside = None;
            for &m in self.ensemble.elites().iter().chain(members) {
                match self.wanted.get_mut(m) {
                    Some(w) => *w = true,
                    None => outside = Some(m),
                }
            }
            self.needed.clear();
            self.needed.extend((0..k).filter(|&j| self.wanted[j]));
            // A member past the ensemble goes to the predictor, which refuses it by name.
            self.needed.extend(outside);
            self.ensemble.predict_members_into(obs, act, n, &self.needed, &mut self.pred)?;
        } else {
            self.ensemble.predict_into(obs, act, n, &mut self.pred)?;
        }
        match self.sampling {
            ModelSampling::Sample => self.pred.sample(members, rng, reward, next_obs)?,
            ModelSampling::Mean => self.pred.means(members, reward, next_obs)?,
        }
        self.ensemble.penalty(&self.pred, self.penalty, penalty)?;
        Ok(())
    }
}
