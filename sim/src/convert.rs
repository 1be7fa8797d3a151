//! The only place where nalgebra meets Rapier's glam types: plain components both ways.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rapier3d_f64::math::{Matrix, Pose, Rotation, Vector};
use wqm_models::SE3;

pub(crate) fn vec3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

pub(crate) fn na3(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

pub(crate) fn mat3(m: &Matrix3<f64>) -> Matrix {
    // Column-major on both sides.
    Matrix::from_cols_array(&[m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)], m[(0, 2)], m[(1, 2)], m[(2, 2)]])
}

pub(crate) fn pose_of(m: &SE3) -> Pose {
    let q = wqm_models::spatial::quaternion_from_matrix(&m.rotation);
    Pose::from_parts(vec3(&m.translation), Rotation::from_xyzw(q.i, q.j, q.k, q.w).normalize())
}

pub(crate) fn se3_of(p: &Pose) -> SE3 {
    let r = p.rotation;
    let q = UnitQuaternion::new_normalize(Quaternion::new(r.w, r.x, r.y, r.z));
    SE3::new(q.to_rotation_matrix().into_inner(), na3(p.translation))
}
