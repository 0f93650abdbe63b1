//! Termination functions for model rollouts: whether a *predicted* next observation `s′` ends
//! the imagined trajectory. Per task, in the variants the reference codebases use
//! (`docs/REFERENCES.md` R7), selected by [`Variant`]. `h = s′[0]` is
//! the height and `θ = s′[1]` the torso angle (observations exclude the x position).
//!
//! | task | [`Variant::Mopo`] (and OfflineRL-Kit for Hopper) | [`Variant::MapleOfficial`] | [`Variant::Polixir`] | [`Variant::Paper`] |
//! |---|---|---|---|---|
//! | hopper | finite ∧ `s′[1:]` < 100 ∧ h > 0.7 ∧ \|θ\| < 0.2 | finite ∧ s′ < 100 ∧ h > 0.7 ∧ \|θ\| < 0.2 | s′ ∈ (−100, 100) ∧ finite ∧ `s′[1:]` < 100 ∧ h > 0.7 ∧ \|θ\| < 0.2 | finite ∧ s′ ∈ (−100, 100) ∧ h > 0.7 ∧ \|θ\| < 0.2 |
//! | walker2d | 0.8 < h < 2 ∧ −1 < θ < 1 | the same ∧ s′ ∈ (−100, 100) | as MAPLE | as MAPLE |
//! | halfcheetah | never | terminates unless every dim ∈ (−100, 100) (so NaN terminates) | as MAPLE | as MAPLE |
//!
//! [`Variant::Paper`] is Appendix D.2 read literally ("truncate trajectories when the predicted
//! next states are out of range of [−100, 100]") on top of the task's posture test; for Hopper
//! it accepts exactly the states [`Variant::Polixir`] accepts, and on every task a non-finite
//! `s′` ends the rollout. HalfCheetah's official and polixir tests compute
//! `not_done = all(s′ > −100) ∧ all(s′ < 100)` (official `static/halfcheetah.py`, polixir
//! `terminal_check.py`), so a NaN prediction terminates there too: all three variants are one
//! test on HalfCheetah.
//!
//! The Hopper "< 100" tests are one-sided on purpose: the references take `abs` of a boolean
//! (`np.abs(next_obs[:, 1:] < 100)`), so the intended `|s′| < 100` is really an upper bound
//! only. We keep that bug, because the variants exist to reproduce the references. NaN compares
//! false, so a NaN dimension fails every strict inequality it appears in.
//!
//! ```
//! use maple_env::Task;
//! use maple_env::termination::{Variant, terminated};
//! let mut s = vec![0.0f32; 11];
//! s[0] = 1.25; // standing
//! assert!(!terminated(Task::Hopper, Variant::Mopo, &s));
//! s[0] = 0.5; // fallen
//! assert!(terminated(Task::Hopper, Variant::Mopo, &s));
//! ```

use crate::Task;

/// Which reference's termination rule.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// MOPO's `static_fns` (OfflineRL-Kit copies Hopper's; its Walker2d and HalfCheetah match
    /// [`Variant::MapleOfficial`]).
    Mopo,
    /// The official MAPLE code (TensorFlow).
    #[default]
    MapleOfficial,
    /// polixir's PyTorch MAPLE port.
    Polixir,
    /// Appendix D.2 literally: every dimension of s′ in (−100, 100), plus the posture test.
    Paper,
}

impl Variant {
    /// All variants.
    pub const ALL: [Variant; 4] =
        [Variant::Mopo, Variant::MapleOfficial, Variant::Polixir, Variant::Paper];
}

fn bounded(s: &[f32]) -> bool {
    s.iter().all(|&x| -100.0 < x && x < 100.0)
}

fn below_100(s: &[f32]) -> bool {
    s.iter().all(|&x| x < 100.0)
}

/// Whether one predicted next observation `s′` (`[obs_dim]`) terminates the rollout.
pub fn terminated(task: Task, variant: Variant, s: &[f32]) -> bool {
    !alive(task, variant, s)
}

/// Whether one predicted next observation keeps the rollout alive.
pub fn alive(task: Task, variant: Variant, s: &[f32]) -> bool {
    let finite = s.iter().all(|x| x.is_finite());
    match task {
        Task::Hopper => {
            let (h, theta) = (s[0], s[1]);
            let posture = h > 0.7 && theta.abs() < 0.2;
            match variant {
                Variant::Mopo => finite && below_100(&s[1..]) && posture,
                Variant::MapleOfficial => finite && below_100(s) && posture,
                Variant::Polixir => bounded(s) && finite && below_100(&s[1..]) && posture,
                Variant::Paper => finite && bounded(s) && posture,
            }
        }
        Task::Walker2d => {
            let (h, theta) = (s[0], s[1]);
            let posture = h > 0.8 && h < 2.0 && theta > -1.0 && theta < 1.0;
            match variant {
                Variant::Mopo => posture,
                Variant::MapleOfficial | Variant::Polixir | Variant::Paper => posture && bounded(s),
            }
        }
        Task::HalfCheetah => match variant {
            Variant::Mopo => true,
            // Both references: `all(s′ > −100) ∧ all(s′ < 100)`; D.2 literally: every
            // dimension in (−100, 100). A NaN is not, so it ends the rollout.
            Variant::MapleOfficial | Variant::Polixir | Variant::Paper => bounded(s),
        },
    }
}

/// Batched form: `next_obs` is `[n, obs_dim]` row-major; writes `done[n]`.
///
/// # Panics
/// If `next_obs.len() != done.len() * obs_dim`.
pub fn terminated_batch(
    task: Task,
    variant: Variant,
    next_obs: &[f32],
    obs_dim: usize,
    done: &mut [bool],
) {
    assert_eq!(next_obs.len(), done.len() * obs_dim, "next_obs must be [n, obs_dim]");
    for (d, s) in done.iter_mut().zip(next_obs.chunks_exact(obs_dim)) {
        *d = terminated(task, variant, s);
    }
}

#[cfg(test)]
mod tests;
