//! Treasure Explorer, the toy task of the paper's Appendix B (Figure 1).
//!
//! Three reachable rooms: the agent starts in the **lower-left** room and, at each of the
//! [`TreasureConfig::horizon`] decisions (5), either goes **right** into the lower-right room
//! and picks the apple (`+1`), or goes **up** into the inaccessible space (the upper-left room),
//! whose object depends on the deployed [`Dynamics`]: a ghost ([`TreasureConfig::ghost_reward`],
//! `−1` in App. B.1, `−10` in the optimal-policy paragraph), nothing (`0`), or the treasure (`+10`).
//! After hitting an object the agent is back in the lower-left room at once, so every decision
//! is taken there. The deployed dynamics is drawn at each [`Env::reset`] according to
//! [`DynamicsDraw`] and never changes within an episode.
//!
//! ## Observation (`[OBS_DIM]` = 9 floats)
//!
//! | index | meaning |
//! |---|---|
//! | `0..3` | one-hot of the room the agent is in (lower-left, lower-right, upper-left); always lower-left at a decision, since the agent returns there at once |
//! | `3..8` | one-hot of the object hit by the previous move: none yet (episode start), apple, ghost, nothing, treasure |
//! | `8` | `t / horizon`, the fraction of decisions already taken (0 at reset) |
//!
//! The deployed dynamics itself is never observed. The first observation is the same in all
//! three dynamics and so is every observation after going right (apple), so a policy can tell
//! the dynamics apart only by going up and seeing what it hits; the object it saw is in the
//! observation for one step only, after which a policy must remember it (a recurrent policy's
//! hidden state) to keep using it. The time feature makes the state at `t = horizon` terminal in
//! the time-augmented MDP, which is why the end of an episode is reported as `terminated`
//! (the objective is the undiscounted 5-step sum; there is nothing after it) and `truncated` is
//! never set.

use crate::{Action, Env, EnvError, Space, StepResult};
use maple_core::Rng;

/// Observation length: 3 (room) + 5 (last object) + 1 (time).
pub const OBS_DIM: usize = 9;
/// Number of actions: right, up.
pub const N_ACTIONS: usize = 2;

/// The deployed dynamics: what the inaccessible (upper-left) space holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Dynamics {
    /// A ghost: [`TreasureConfig::ghost_reward`].
    Ghost,
    /// Nothing: [`TreasureConfig::nothing_reward`].
    Nothing,
    /// The treasure: [`TreasureConfig::treasure_reward`].
    Treasure,
}

impl Dynamics {
    /// All three, in the paper's order (Figure 2(c)).
    pub const ALL: [Dynamics; 3] = [Dynamics::Ghost, Dynamics::Nothing, Dynamics::Treasure];

    /// A short lowercase name (`ghost`, `nothing`, `treasure`).
    pub fn name(self) -> &'static str {
        match self {
            Dynamics::Ghost => "ghost",
            Dynamics::Nothing => "nothing",
            Dynamics::Treasure => "treasure",
        }
    }

    /// The object hit when going up in this dynamics.
    pub fn object(self) -> Object {
        match self {
            Dynamics::Ghost => Object::Ghost,
            Dynamics::Nothing => Object::Nothing,
            Dynamics::Treasure => Object::Treasure,
        }
    }
}

/// How the deployed dynamics is chosen at each reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DynamicsDraw {
    /// Always this one.
    Fixed(Dynamics),
    /// Uniformly from the three (the paper's training distribution, App. B.2).
    Uniform,
    /// The treasure dynamics with probability `percent`/100, else ghost or nothing with equal
    /// probability (App. B.3: "with a larger probability of training with the treasure dynamics
    /// model, the return of adaptable policy would be larger").
    TreasureFavoured {
        /// Chance of the treasure dynamics, in percent (0–100).
        percent: u8,
    },
}

impl From<Dynamics> for DynamicsDraw {
    fn from(d: Dynamics) -> Self {
        DynamicsDraw::Fixed(d)
    }
}

/// The two moves available in the lower-left room.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Move {
    /// Into the lower-right room: the apple.
    Right,
    /// Into the inaccessible space (upper-left room): the dynamics' object.
    Up,
}

impl Move {
    /// Both moves, by action index.
    pub const ALL: [Move; 2] = [Move::Right, Move::Up];

    /// The action index (`Right = 0`, `Up = 1`).
    pub fn index(self) -> usize {
        match self {
            Move::Right => 0,
            Move::Up => 1,
        }
    }

    /// The move with action index `i`, if any.
    pub fn from_index(i: usize) -> Option<Move> {
        Move::ALL.get(i).copied()
    }

    /// `"R"` or `"U"`.
    pub fn letter(self) -> &'static str {
        match self {
            Move::Right => "R",
            Move::Up => "U",
        }
    }
}

/// Rooms of the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Room {
    /// The start room, where every decision is taken.
    LowerLeft,
    /// The apple's room.
    LowerRight,
    /// The inaccessible space.
    UpperLeft,
}

impl Room {
    fn index(self) -> usize {
        match self {
            Room::LowerLeft => 0,
            Room::LowerRight => 1,
            Room::UpperLeft => 2,
        }
    }
}

/// The object hit by the previous move, as observed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Object {
    /// No move yet (episode start).
    None,
    /// The apple (lower-right room).
    Apple,
    /// The ghost (ghost dynamics).
    Ghost,
    /// An empty inaccessible space (nothing dynamics).
    Nothing,
    /// The treasure (treasure dynamics).
    Treasure,
}

impl Object {
    fn index(self) -> usize {
        match self {
            Object::None => 0,
            Object::Apple => 1,
            Object::Ghost => 2,
            Object::Nothing => 3,
            Object::Treasure => 4,
        }
    }
}

/// Rewards, horizon and the training-time penalty. Defaults: the paper's App. B.1.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TreasureConfig {
    /// Reward for the apple (lower-right room). Default 1 (App. B.1).
    pub apple_reward: f64,
    /// Reward for hitting the ghost. Default −1 (App. B.1; the optimal-policy paragraph uses −10).
    pub ghost_reward: f64,
    /// Reward for an empty inaccessible space. Default 0 (App. B.1, "nothing").
    pub nothing_reward: f64,
    /// Reward for the treasure. Default 10 (App. B.1).
    pub treasure_reward: f64,
    /// Decisions per episode. Default 5 (App. B.1).
    pub horizon: usize,
    /// Added to the reward of every move up (enter the inaccessible space), whatever the
    /// dynamics. Default 0; the conservative policy is trained with a large positive value
    /// ("large penalties when the agent reaches the inaccessible space", App. B.2).
    pub up_penalty: f64,
}

impl Default for TreasureConfig {
    fn default() -> Self {
        TreasureConfig {
            apple_reward: 1.0,
            ghost_reward: -1.0,
            nothing_reward: 0.0,
            treasure_reward: 10.0,
            horizon: 5,
            up_penalty: 0.0,
        }
    }
}

impl TreasureConfig {
    /// The reward of `mv` under `dynamics` (penalty included) and the object hit: the whole
    /// transition model, which is deterministic and the same at every step.
    pub fn transition(&self, dynamics: Dynamics, mv: Move) -> (Object, f64) {
        match mv {
            Move::Right => (Object::Apple, self.apple_reward),
            Move::Up => {
                let r = match dynamics {
                    Dynamics::Ghost => self.ghost_reward,
                    Dynamics::Nothing => self.nothing_reward,
                    Dynamics::Treasure => self.treasure_reward,
                };
                (dynamics.object(), r - self.up_penalty)
            }
        }
    }

    /// The observation after `t` decisions with last object `last`.
    pub fn observation(&self, last: Object, t: usize) -> Vec<f32> {
        let mut o = vec![0.0; OBS_DIM];
        o[Room::LowerLeft.index()] = 1.0;
        o[3 + last.index()] = 1.0;
        o[8] = t as f32 / self.horizon.max(1) as f32;
        o
    }
}

/// The Treasure-Explorer environment.
#[derive(Clone, Debug)]
pub struct TreasureExplorer {
    cfg: TreasureConfig,
    draw: DynamicsDraw,
    dynamics: Dynamics,
    t: usize,
    last: Object,
    active: bool,
}

impl TreasureExplorer {
    /// An environment with `cfg`, drawing its dynamics per reset with `draw`. Call
    /// [`Env::reset`] before stepping.
    pub fn new(cfg: TreasureConfig, draw: DynamicsDraw) -> Self {
        let dynamics = match draw {
            DynamicsDraw::Fixed(d) => d,
            DynamicsDraw::Uniform | DynamicsDraw::TreasureFavoured { .. } => Dynamics::Ghost,
        };
        TreasureExplorer { cfg, draw, dynamics, t: 0, last: Object::None, active: false }
    }

    /// The configuration.
    pub fn config(&self) -> &TreasureConfig {
        &self.cfg
    }

    /// The dynamics deployed in the current episode (hidden from the agent).
    pub fn dynamics(&self) -> Dynamics {
        self.dynamics
    }

    /// Decisions taken in the current episode.
    pub fn t(&self) -> usize {
        self.t
    }
}

impl Env for TreasureExplorer {
    fn observation_space(&self) -> Space {
        Space::Box { low: vec![0.0; OBS_DIM], high: vec![1.0; OBS_DIM] }
    }

    fn action_space(&self) -> Space {
        Space::Discrete(N_ACTIONS)
    }

    /// Draws the dynamics (one `rng.below(3)` draw under [`DynamicsDraw::Uniform`]; under
    /// [`DynamicsDraw::TreasureFavoured`] one `rng.below(100)`, then one `rng.below(2)` when it
    /// is not the treasure; none when fixed) and puts the agent in the lower-left room.
    fn reset(&mut self, rng: &mut Rng) -> Vec<f32> {
        self.dynamics = match self.draw {
            DynamicsDraw::Fixed(d) => d,
            DynamicsDraw::Uniform => Dynamics::ALL[rng.below(3)],
            DynamicsDraw::TreasureFavoured { percent } => {
                if rng.below(100) < usize::from(percent) {
                    Dynamics::Treasure
                } else {
                    [Dynamics::Ghost, Dynamics::Nothing][rng.below(2)]
                }
            }
        };
        self.t = 0;
        self.last = Object::None;
        self.active = true;
        self.cfg.observation(self.last, 0)
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult, EnvError> {
        if !self.active {
            return Err(EnvError::NeedsReset);
        }
        let mv = match action {
            Action::Discrete(i) => Move::from_index(i),
            Action::Continuous(_) => None,
        }
        .ok_or_else(|| EnvError::InvalidAction {
            action: action.to_string(),
            space: self.action_space().to_string(),
        })?;
        let (obj, reward) = self.cfg.transition(self.dynamics, mv);
        self.last = obj;
        self.t += 1;
        let terminated = self.t >= self.cfg.horizon;
        self.active = !terminated;
        Ok(StepResult {
            obs: self.cfg.observation(obj, self.t),
            reward,
            terminated,
            truncated: false,
        })
    }
}

#[cfg(test)]
mod tests;
