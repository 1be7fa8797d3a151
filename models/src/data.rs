//! Mutable work space of the algorithms, sized once from the model.

use nalgebra::{DMatrix, DVector, Matrix3xX, Matrix6xX, Vector3};

use crate::model::Model;
use crate::spatial::{Force, Inertia, Motion, SE3};

/// Intermediate and final results of the algorithms for one [`Model`] (Pinocchio's `Data`).
///
/// Every buffer is allocated in [`Data::new`]; no algorithm allocates afterwards. Per-body arrays
/// have one entry per body (root first), per-frame arrays one per frame.
#[derive(Clone, Debug)]
pub struct Data {
    /// `liMi`: placement of body i in its parent body (the root's in the world), per body.
    pub li_m_i: Vec<SE3>,
    /// `oMi`: placement of body i in the world, per body.
    pub o_m_i: Vec<SE3>,
    /// `oMf`: placement of frame f in the world, per frame.
    pub o_m_f: Vec<SE3>,
    /// Twist of body i in its own frame, per body.
    pub v: Vec<Motion>,
    /// Spatial acceleration of body i in its own frame as used by the last RNEA, per body.
    pub a: Vec<Motion>,
    /// Spatial acceleration of body i at zero generalized acceleration and without gravity
    /// (the bias `Jdot v` in spatial form), per body.
    pub a_bias: Vec<Motion>,
    /// Spatial force transmitted by the joint of body i, in body i's frame, per body.
    pub f: Vec<Force>,
    /// Composite rigid-body inertia of the subtree of body i, in body i's frame, per body.
    pub ycrb: Vec<Inertia>,
    /// Joint-space inertia matrix `M(q)` (nv x nv, full and symmetric).
    pub mass_matrix: DMatrix<f64>,
    /// Nonlinear effects `h(q, v) = C(q, v) v + g(q)` (nv).
    pub nle: DVector<f64>,
    /// Generalized gravity `g(q)` (nv).
    pub gravity: DVector<f64>,
    /// Joint torques of the last RNEA (nv; the first 6 are the base wrench in the base frame).
    pub tau: DVector<f64>,
    /// Motion subspace of every degree of freedom in the world frame (6 x nv), Pinocchio's
    /// `data.J`: column k is the spatial twist (at the world origin) for a unit rate of dof k.
    pub joint_jacobians: Matrix6xX<f64>,
    /// Mass of the subtree of each body, kg.
    pub subtree_mass: Vec<f64>,
    /// Centre of mass of the subtree of each body in the world frame, m.
    pub subtree_com: Vec<Vector3<f64>>,
    /// Centre of mass of the whole robot in the world frame, m.
    pub com: Vector3<f64>,
    /// Jacobian of the centre of mass, world frame (3 x nv).
    pub com_jacobian: Matrix3xX<f64>,
}

impl Data {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Self {
        let nb = model.bodies().len();
        let nf = model.frames().len();
        let nv = model.nv();
        Self {
            li_m_i: vec![SE3::identity(); nb],
            o_m_i: vec![SE3::identity(); nb],
            o_m_f: vec![SE3::identity(); nf],
            v: vec![Motion::zero(); nb],
            a: vec![Motion::zero(); nb],
            a_bias: vec![Motion::zero(); nb],
            f: vec![Force::zero(); nb],
            ycrb: vec![Inertia::zero(); nb],
            mass_matrix: DMatrix::zeros(nv, nv),
            nle: DVector::zeros(nv),
            gravity: DVector::zeros(nv),
            tau: DVector::zeros(nv),
            joint_jacobians: Matrix6xX::zeros(nv),
            subtree_mass: vec![0.0; nb],
            subtree_com: vec![Vector3::zeros(); nb],
            com: Vector3::zeros(),
            com_jacobian: Matrix3xX::zeros(nv),
        }
    }
}
