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
mod tests {
    use super::*;

    fn hopper(h: f32, theta: f32) -> Vec<f32> {
        let mut s = vec![0.0; 11];
        s[0] = h;
        s[1] = theta;
        s
    }

    fn walker(h: f32, theta: f32) -> Vec<f32> {
        let mut s = vec![0.0; 17];
        s[0] = h;
        s[1] = theta;
        s
    }

    #[test]
    fn hopper_height_and_angle_boundaries_are_strict() {
        for v in Variant::ALL {
            assert!(alive(Task::Hopper, v, &hopper(0.7001, 0.0)));
            assert!(!alive(Task::Hopper, v, &hopper(0.7, 0.0)), "{v:?}");
            assert!(alive(Task::Hopper, v, &hopper(1.2, 0.1999)));
            assert!(!alive(Task::Hopper, v, &hopper(1.2, 0.2)));
            assert!(!alive(Task::Hopper, v, &hopper(1.2, -0.2)));
            assert!(alive(Task::Hopper, v, &hopper(1.2, -0.1999)));
        }
    }

    #[test]
    fn hopper_upper_bound_only_and_variant_differences() {
        // A huge negative velocity passes MOPO and MAPLE (one-sided bug) but not polixir.
        let mut s = hopper(1.2, 0.0);
        s[7] = -150.0;
        assert!(alive(Task::Hopper, Variant::Mopo, &s));
        assert!(alive(Task::Hopper, Variant::MapleOfficial, &s));
        assert!(!alive(Task::Hopper, Variant::Polixir, &s));
        assert!(!alive(Task::Hopper, Variant::Paper, &s));
        // −100 exactly is outside the paper's open range too; −99.99 is inside.
        s[7] = -100.0;
        assert!(!alive(Task::Hopper, Variant::Paper, &s));
        s[7] = -99.99;
        assert!(alive(Task::Hopper, Variant::Paper, &s));
        // 100 exactly fails everywhere ("< 100").
        s[7] = 100.0;
        for v in Variant::ALL {
            assert!(!alive(Task::Hopper, v, &s));
        }
        s[7] = 99.99;
        for v in Variant::ALL {
            assert!(alive(Task::Hopper, v, &s));
        }
        // Height ≥ 100: MOPO ignores dim 0 in the bound (only h > 0.7), MAPLE includes it.
        let s = hopper(150.0, 0.0);
        assert!(alive(Task::Hopper, Variant::Mopo, &s));
        assert!(!alive(Task::Hopper, Variant::MapleOfficial, &s));
        assert!(!alive(Task::Hopper, Variant::Polixir, &s));
        assert!(!alive(Task::Hopper, Variant::Paper, &s));
    }

    /// On Hopper the paper's rule accepts exactly what polixir's accepts.
    #[test]
    fn hopper_paper_equals_polixir() {
        let mut rng = maple_core::Rng::new(4);
        for _ in 0..20_000 {
            let s: Vec<f32> = (0..11).map(|_| 260.0 * (rng.uniform() - 0.5)).collect();
            let mut t = s.clone();
            t[0] = 0.7 + rng.uniform();
            t[1] = 0.4 * (rng.uniform() - 0.5);
            for x in [&s, &t] {
                assert_eq!(
                    alive(Task::Hopper, Variant::Paper, x),
                    alive(Task::Hopper, Variant::Polixir, x)
                );
            }
        }
    }

    #[test]
    fn hopper_non_finite_terminates() {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut s = hopper(1.2, 0.0);
            s[5] = bad;
            for v in Variant::ALL {
                assert!(terminated(Task::Hopper, v, &s), "{v:?} {bad}");
            }
        }
    }

    #[test]
    fn walker_boundaries() {
        for v in Variant::ALL {
            assert!(alive(Task::Walker2d, v, &walker(0.8001, 0.0)));
            assert!(!alive(Task::Walker2d, v, &walker(0.8, 0.0)));
            assert!(alive(Task::Walker2d, v, &walker(1.9999, 0.0)));
            assert!(!alive(Task::Walker2d, v, &walker(2.0, 0.0)));
            assert!(!alive(Task::Walker2d, v, &walker(1.2, 1.0)));
            assert!(!alive(Task::Walker2d, v, &walker(1.2, -1.0)));
            assert!(alive(Task::Walker2d, v, &walker(1.2, -0.9999)));
        }
        let mut s = walker(1.2, 0.0);
        s[10] = -100.0;
        assert!(alive(Task::Walker2d, Variant::Mopo, &s));
        assert!(!alive(Task::Walker2d, Variant::MapleOfficial, &s));
        assert!(!alive(Task::Walker2d, Variant::Polixir, &s));
        s[10] = -99.99;
        assert!(alive(Task::Walker2d, Variant::MapleOfficial, &s));
    }

    #[test]
    fn cheetah_bounds() {
        let mut s = vec![0.0f32; 17];
        for v in Variant::ALL {
            assert!(alive(Task::HalfCheetah, v, &s));
        }
        for x in [100.0, -100.0, f32::INFINITY] {
            s[3] = x;
            assert!(alive(Task::HalfCheetah, Variant::Mopo, &s));
            assert!(!alive(Task::HalfCheetah, Variant::MapleOfficial, &s));
            assert!(!alive(Task::HalfCheetah, Variant::Polixir, &s));
            assert!(!alive(Task::HalfCheetah, Variant::Paper, &s));
        }
        s[3] = 99.99;
        assert!(alive(Task::HalfCheetah, Variant::MapleOfficial, &s));
        assert!(alive(Task::HalfCheetah, Variant::Paper, &s));
        s[3] = -99.99;
        assert!(alive(Task::HalfCheetah, Variant::Polixir, &s));
        // NaN: the references' `all(s′ > −100) ∧ all(s′ < 100)` is false, so it terminates in
        // every variant but MOPO's (which never terminates HalfCheetah).
        s[3] = f32::NAN;
        for v in [Variant::MapleOfficial, Variant::Polixir, Variant::Paper] {
            assert!(!alive(Task::HalfCheetah, v, &s), "{v:?} keeps a NaN alive");
        }
        assert!(alive(Task::HalfCheetah, Variant::Mopo, &s));
        let mut w = vec![0.0f32; 17];
        w[0] = 1.25;
        w[5] = f32::NAN;
        assert!(!alive(Task::Walker2d, Variant::Paper, &w));
    }

    #[test]
    fn batch_matches_single() {
        let rows = [hopper(1.2, 0.0), hopper(0.5, 0.0), hopper(1.2, 0.3)];
        let flat: Vec<f32> = rows.concat();
        let mut done = vec![false; 3];
        terminated_batch(Task::Hopper, Variant::MapleOfficial, &flat, 11, &mut done);
        assert_eq!(done, vec![false, true, true]);
    }
}
