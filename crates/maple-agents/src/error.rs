//! The agents' error type.

/// A configuration or input that cannot work, with what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AgentError {
    /// A configuration field is out of its valid range.
    #[error("invalid config: {field} = {value}: {why}")]
    Config {
        /// The field, e.g. `ppo.clip_eps`.
        field: &'static str,
        /// Its value, as written.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
    /// Buffers whose lengths must agree do not.
    #[error("shape mismatch in {what}: expected {expected}, got {actual}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        actual: usize,
    },
}
