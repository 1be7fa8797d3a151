//! The one error type of `wqm-wbc` (construction and settings; a control tick never errors: it
//! reports a fallback in its status).

/// What can go wrong when building a controller.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WbcError {
    /// Settings that do not parse or are out of range.
    #[error("controller settings {origin}: {message}")]
    Settings {
        /// The file or text the settings came from.
        origin: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The robot description lacks what the controller needs.
    #[error("robot: {0}")]
    Model(#[from] wqm_models::ModelError),
    /// The robot does not have the structure the controller expects.
    #[error("robot structure: {what}: expected {expected}, found {found}")]
    Structure {
        /// What was checked.
        what: &'static str,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
}
