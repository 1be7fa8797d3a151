//! Shared helpers of the models tests: the two test robots and reproducible random states.
#![allow(dead_code)]

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wqm_models::{Model, Robot};

/// The embedded wqm robot and the branchy test robot.
pub fn models() -> Vec<(&'static str, Model)> {
    vec![
        ("wqm", Robot::wqm().expect("embedded robot").model),
        ("branchy", Model::from_urdf_str(include_str!("../urdf/branchy.urdf")).expect("branchy URDF")),
    ]
}

/// A random state: base anywhere near the origin with a random orientation, joints within their
/// limits (continuous ones in [-pi, pi]), velocities and accelerations of order one.
pub fn random_state(model: &Model, rng: &mut ChaCha8Rng) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let mut q = model.neutral();
    for i in 0..3 {
        q[i] = rng.random_range(-1.0..1.0);
    }
    let quat: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
    let n = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
    for i in 0..4 {
        q[3 + i] = quat[i] / n;
    }
    for j in model.joints() {
        let lo = j.limits.lower.max(-std::f64::consts::PI);
        let hi = j.limits.upper.min(std::f64::consts::PI);
        q[j.idx_q] = rng.random_range(lo..=hi);
    }
    let v = DVector::from_fn(model.nv(), |_, _| rng.random_range(-1.5..1.5));
    let a = DVector::from_fn(model.nv(), |_, _| rng.random_range(-3.0..3.0));
    (q, v, a)
}

/// A seeded generator (ChaCha8, portable across rand versions).
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
