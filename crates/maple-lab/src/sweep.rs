//! Sweeps: grids of `maple train` runs from a sweep file ([`file`](mod@file)), their state read
//! from the run directories ([`plan`](mod@plan)), and their scores as the appendix's Table 3 and its
//! best-against-loosest comparisons ([`cells`]). Executing a plan (a local job pool, a Slurm
//! array) and drawing its figures are the front end's.

pub mod cells;
pub mod file;
pub mod plan;

pub use cells::SweepCells;
pub use file::{Point, SweepFile};
pub use plan::{PlannedRun, State, SweepPlan, plan};
