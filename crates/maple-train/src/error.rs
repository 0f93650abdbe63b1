//! The training loops' error type.

/// Why a training run could not start or continue.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An agent configuration or buffer was rejected.
    #[error(transparent)]
    Agent(#[from] maple_agents::AgentError),
    /// The environment rejected an action.
    #[error(transparent)]
    Env(#[from] maple_env::EnvError),
    /// A run configuration field is out of range.
    #[error("invalid config: {field} = {value}: {why}")]
    Config {
        /// The field, e.g. `treasure.iterations`.
        field: &'static str,
        /// Its value.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
}
