//! The optional clock of the update's parts (`maple bench`'s roofline of the update): the
//! update's steps run through [`ContextSac::timed`], which reads the clock only while
//! profiling is on.

use std::time::Instant;

use super::ContextSac;

/// Wall seconds of the parts of the updates since [`ContextSac::set_profiling`] switched the
/// clock on (`maple bench`'s roofline of the update). Each part is timed around the calls that
/// do it, whatever runs inside in parallel.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateProfile {
    /// Updates timed.
    pub updates: u64,
    /// Step 1: both GRUs over the windows and the extra step, and the embeddings.
    pub gru_forward: f64,
    /// The actor at the current inputs, its sample for the temperature and actor steps, and
    /// the temperature step.
    pub actor_forward: f64,
    /// Step 2: the next-state actor and both target critics, the Bellman target.
    pub target: f64,
    /// Step 3's critics: forward, loss, backward of both.
    pub critics: f64,
    /// Step 3's value embedding and value GRU backward.
    pub value_extractor_backward: f64,
    /// Step 5 without the extractor: both critics on the actor's actions, their input
    /// gradients, the head, the actor's backward.
    pub actor_backward: f64,
    /// Step 5's policy embedding and policy GRU backward.
    pub policy_extractor_backward: f64,
    /// VariBAD's auxiliary heads and decoders (forward, loss, backward), both sides.
    pub vae: f64,
    /// The Adam steps and the Polyak averaging.
    pub optimisers: f64,
}

/// One part of [`UpdateProfile`].
#[derive(Clone, Copy, Debug)]
pub(super) enum Part {
    GruForward,
    ActorForward,
    Target,
    Critics,
    ValueExtractorBackward,
    ActorBackward,
    PolicyExtractorBackward,
    Vae,
    Optimisers,
}

/// Whether updates time their parts, and the times so far.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Profiler {
    on: bool,
    profile: UpdateProfile,
}

impl Profiler {
    /// Counts one finished update (while profiling).
    pub(super) fn count_update(&mut self) {
        self.profile.updates += u64::from(self.on);
    }

    fn slot(&mut self, part: Part) -> &mut f64 {
        let p = &mut self.profile;
        match part {
            Part::GruForward => &mut p.gru_forward,
            Part::ActorForward => &mut p.actor_forward,
            Part::Target => &mut p.target,
            Part::Critics => &mut p.critics,
            Part::ValueExtractorBackward => &mut p.value_extractor_backward,
            Part::ActorBackward => &mut p.actor_backward,
            Part::PolicyExtractorBackward => &mut p.policy_extractor_backward,
            Part::Vae => &mut p.vae,
            Part::Optimisers => &mut p.optimisers,
        }
    }
}

impl ContextSac {
    /// Switches the timing of the update's parts on or off and resets the times
    /// ([`ContextSac::profile`]). Off by default; it adds two clock reads per part.
    pub fn set_profiling(&mut self, on: bool) {
        self.profiler = Profiler { on, profile: UpdateProfile::default() };
    }

    /// The update's parts timed since [`ContextSac::set_profiling`].
    pub fn profile(&self) -> UpdateProfile {
        self.profiler.profile
    }

    /// Runs one step of the update, adding its wall seconds to `part` while profiling.
    pub(super) fn timed<R>(&mut self, part: Part, step: impl FnOnce(&mut Self) -> R) -> R {
        let start = self.profiler.on.then(Instant::now);
        let out = step(self);
        if let Some(t) = start {
            *self.profiler.slot(part) += t.elapsed().as_secs_f64();
        }
        out
    }
}
