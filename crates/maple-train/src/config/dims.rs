//! The dimension checks of a run's inputs against its task.

use maple_data::Trajectories;
use maple_dynamics::Ensemble;
use maple_env::Task;

use crate::error::RunError;

/// The task's `(S, A)`, after checking that the data have them.
pub fn check_data_dims(task: Task, traj: &Trajectories) -> Result<(usize, usize), RunError> {
    let need = (task.obs_dim(), task.act_dim());
    let t = &traj.transitions;
    let data = (t.obs_dim, t.act_dim);
    if data != need {
        return Err(RunError::Dims { task, need, data, ensemble: None });
    }
    Ok(need)
}

/// The task's `(S, A)`, after checking that the data and the ensemble have the same dims.
pub fn check_dims(
    task: Task,
    traj: &Trajectories,
    ensemble: &Ensemble,
) -> Result<(usize, usize), RunError> {
    let need = (task.obs_dim(), task.act_dim());
    let t = &traj.transitions;
    let data = (t.obs_dim, t.act_dim);
    let ens = (ensemble.obs_dim(), ensemble.act_dim());
    if data != need || ens != need {
        return Err(RunError::Dims { task, need, data, ensemble: Some(ens) });
    }
    Ok(need)
}
