//! The one error type of `wqm-models`.

use std::path::PathBuf;

/// Everything that can go wrong when loading a robot or calling an algorithm with bad input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or misses required attributes.
    #[error("URDF parse error: {0}")]
    UrdfParse(String),
    /// A joint type this library does not model inside the tree.
    #[error("joint '{joint}' has type '{kind}', which is not supported inside the tree (supported: revolute, continuous, prismatic, fixed; the root is always a free flyer)")]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// URDF joint type.
        kind: String,
    },
    /// A joint refers to a link that is not defined.
    #[error("joint '{joint}' refers to {role} link '{link}', which is not defined")]
    UnknownLink {
        /// Joint name.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// Two joints share a child link: the URDF is not a tree.
    #[error("link '{link}' is the child of several joints ({joints:?}): kinematic loops are not supported")]
    Loop {
        /// The link with several parents.
        link: String,
        /// The joints naming it as child.
        joints: Vec<String>,
    },
    /// The URDF has no root link or several.
    #[error("the URDF must have exactly one root link, found {roots:?}")]
    Roots {
        /// The links without parent joint.
        roots: Vec<String>,
    },
    /// Two elements with the same name.
    #[error("duplicate {what} name '{name}'")]
    Duplicate {
        /// `link` or `joint`.
        what: &'static str,
        /// The repeated name.
        name: String,
    },
    /// An inertia that no physical body can have.
    #[error("link '{link}' has a non-physical inertia: {reason}")]
    NonPhysicalInertia {
        /// Link name.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// A joint moves a subtree without any mass or inertia (usually a missing `<inertial>`).
    #[error("joint '{joint}' moves link '{link}' and its subtree, which carry no mass and no inertia: add an <inertial> to '{link}'")]
    MissingInertia {
        /// Joint name.
        joint: String,
        /// The child link.
        link: String,
    },
    /// A joint axis of zero length or with non-finite components.
    #[error("joint '{joint}' has an invalid axis {axis:?}: expected a non-zero finite vector")]
    InvalidAxis {
        /// Joint name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint's limits are inconsistent.
    #[error("joint '{joint}' has invalid limits: {reason}")]
    InvalidLimits {
        /// Joint name.
        joint: String,
        /// What is wrong.
        reason: String,
    },
    /// A joint name that the model does not have.
    #[error("unknown joint '{name}'; valid joints: {}", valid.join(", "))]
    UnknownJoint {
        /// The requested name.
        name: String,
        /// All joint names, in model order.
        valid: Vec<String>,
    },
    /// A frame name that the model does not have.
    #[error("unknown frame '{name}'; valid frames: {}", valid.join(", "))]
    UnknownFrame {
        /// The requested name.
        name: String,
        /// All frame names.
        valid: Vec<String>,
    },
    /// A vector of the wrong length.
    #[error("{what} has length {got}, expected {expected} ({layout})")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
        /// The expected layout, e.g. the joint order.
        layout: String,
    },
    /// A configuration that is not on the manifold or not finite.
    #[error("invalid configuration: {0}")]
    InvalidConfiguration(String),
    /// The robot description TOML is malformed or inconsistent with the URDF.
    #[error("robot description {file}: {message}")]
    Spec {
        /// The TOML file (or `<embedded>`).
        file: String,
        /// What is wrong.
        message: String,
    },
    /// Inverse kinematics did not converge.
    #[error("arm IK did not converge: best position error {position_error_m:.4} m, orientation error {orientation_error_rad:.4} rad after {attempts} attempts")]
    IkNotConverged {
        /// Best position error reached, m.
        position_error_m: f64,
        /// Best orientation error reached, rad.
        orientation_error_rad: f64,
        /// Number of restarts tried.
        attempts: usize,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, ModelError>;
