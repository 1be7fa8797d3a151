//! Policies bundled with the crate (`models/policies/`), embedded in the binary so that
//! `wqm compare` runs them from anywhere. How each was trained is in `models/policies/README.md`.

/// An embedded ONNX policy and its deploy contract (equal when the names are).
#[derive(Clone, Copy, Debug)]
pub struct BundledPolicy {
    /// Controller name (`rfm`).
    pub name: &'static str,
    /// The actor ONNX file.
    pub actor: &'static [u8],
    /// The history encoder of a two-file student, if any.
    pub encoder: Option<&'static [u8]>,
    /// The deploy TOML.
    pub deploy: &'static str,
    /// Where the files are in the repository (for messages and manifests).
    pub path: &'static str,
}

/// The project's own whole-body policy for the WQM: a plain actor on the seed's observation,
/// warm-started by imitation of the weighted QP (DAgger), trained with `wqm train`.
pub const RFM: BundledPolicy = BundledPolicy {
    name: "rfm",
    actor: include_bytes!("../policies/rfm/actor.onnx"),
    encoder: None,
    deploy: include_str!("../policies/rfm/deploy.toml"),
    path: "models/policies/rfm",
};

impl PartialEq for BundledPolicy {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
    }
}

/// Every bundled policy.
pub const BUNDLED: &[BundledPolicy] = &[RFM];

/// The bundled policy called `name`.
pub fn bundled(name: &str) -> Option<&'static BundledPolicy> {
    BUNDLED.iter().find(|p| p.name == name)
}
