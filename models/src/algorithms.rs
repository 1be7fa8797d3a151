//! Rigid-body algorithms on `(model, data, q, v, ...)`, named after their papers as in Pinocchio.
//!
//! All of them work in body-local coordinates (Featherstone, "Rigid Body Dynamics Algorithms",
//! 2008): RNEA (Luh, Walker and Paul), CRBA (Walker and Orin), plus forward kinematics, frame
//! Jacobians, the classical acceleration bias `Jdot v` of a frame, the centre of mass and its
//! Jacobian, and integration on the configuration manifold. None allocates: every buffer is in
//! [`Data`].

use nalgebra::{DVector, Matrix3, Matrix6xX, Quaternion, UnitQuaternion, Vector3};

use crate::data::Data;
use crate::error::{ModelError, Result};
use crate::model::{JointKind, Model};
use crate::spatial::{exp6, log6, quaternion_from_matrix, Force, Motion, SE3};

/// In which coordinates a frame quantity is expressed (Pinocchio's `ReferenceFrame`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// Spatial quantity in world coordinates, at the world origin.
    World,
    /// In the frame's own coordinates, at its origin.
    Local,
    /// At the frame's origin, axes aligned with the world (the usual choice for task-space control).
    LocalWorldAligned,
}

fn check_q(model: &Model, q: &DVector<f64>) -> Result<()> {
    if q.len() != model.nq() {
        return Err(ModelError::Dimension { what: "q", expected: model.nq(), got: q.len(), layout: model.q_layout() });
    }
    Ok(())
}

fn check_v(model: &Model, v: &DVector<f64>, what: &'static str) -> Result<()> {
    if v.len() != model.nv() {
        return Err(ModelError::Dimension { what, expected: model.nv(), got: v.len(), layout: model.v_layout() });
    }
    Ok(())
}

/// World placement of the base from `q[0..7] = [x y z qx qy qz qw]` (the quaternion is normalised).
pub fn base_placement(q: &DVector<f64>) -> SE3 {
    let quat = UnitQuaternion::new_normalize(Quaternion::new(q[6], q[3], q[4], q[5]));
    SE3::new(*quat.to_rotation_matrix().matrix(), Vector3::new(q[0], q[1], q[2]))
}

/// Base twist `v[0..6]` in the base frame.
#[inline]
fn base_motion(v: &DVector<f64>) -> Motion {
    Motion::new(Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]))
}

/// Placements `liMi` and `oMi` of every body.
fn placements(model: &Model, data: &mut Data, q: &DVector<f64>) {
    let root = base_placement(q);
    data.li_m_i[0] = root;
    data.o_m_i[0] = root;
    for joint in model.joints() {
        let i = joint.body;
        let body = &model.bodies()[i];
        let parent = body.parent.unwrap_or(0);
        let qi = q[joint.idx_q];
        let li = match joint.kind {
            JointKind::Prismatic => SE3::new(
                body.placement.rotation,
                body.placement.translation + body.placement.rotation * (joint.axis * qi),
            ),
            _ => body.placement.compose(&joint.joint_transform(qi)),
        };
        data.li_m_i[i] = li;
        data.o_m_i[i] = data.o_m_i[parent].compose(&li);
    }
}

/// Twists `v_i` and bias accelerations `a_bias_i` (zero generalized acceleration, no gravity).
fn velocities(model: &Model, data: &mut Data, v: &DVector<f64>) {
    data.v[0] = base_motion(v);
    // With the free flyer in local coordinates the joint bias c = v x (S v) vanishes.
    data.a_bias[0] = Motion::zero();
    for joint in model.joints() {
        let i = joint.body;
        let parent = model.bodies()[i].parent.unwrap_or(0);
        let vj = joint.motion_subspace().scale(v[joint.idx_v]);
        let li = &data.li_m_i[i];
        let vi = li.act_inv_motion(&data.v[parent]).add(&vj);
        data.a_bias[i] = li.act_inv_motion(&data.a_bias[parent]).add(&vi.cross_motion(&vj));
        data.v[i] = vi;
    }
}

/// Forward kinematics: placements of every body (`data.li_m_i`, `data.o_m_i`).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &DVector<f64>) -> Result<()> {
    check_q(model, q)?;
    placements(model, data, q);
    Ok(())
}

/// Forward kinematics with velocities: placements, body twists `data.v` and the bias
/// accelerations `data.a_bias` used by [`frame_classical_acceleration`].
pub fn forward_kinematics_velocity(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) -> Result<()> {
    check_q(model, q)?;
    check_v(model, v, "v")?;
    placements(model, data, q);
    velocities(model, data, v);
    Ok(())
}

/// World placements of all frames `data.o_m_f` from the body placements of the last forward kinematics.
pub fn update_frame_placements(model: &Model, data: &mut Data) {
    for (f, frame) in model.frames().iter().enumerate() {
        data.o_m_f[f] = data.o_m_i[frame.body].compose(&frame.placement);
    }
}

/// Fills `data.joint_jacobians` (world motion subspace of every dof) from the body placements.
pub fn compute_joint_jacobians(model: &Model, data: &mut Data) {
    let root = data.o_m_i[0];
    for k in 0..6 {
        let mut e = Motion::zero();
        if k < 3 {
            e.linear[k] = 1.0;
        } else {
            e.angular[k - 3] = 1.0;
        }
        set_column(&mut data.joint_jacobians, k, &root.act_motion(&e));
    }
    for joint in model.joints() {
        let col = data.o_m_i[joint.body].act_motion(&joint.motion_subspace());
        set_column(&mut data.joint_jacobians, joint.idx_v, &col);
    }
}

#[inline]
fn set_column(j: &mut Matrix6xX<f64>, k: usize, m: &Motion) {
    for r in 0..3 {
        j[(r, k)] = m.linear[r];
        j[(r + 3, k)] = m.angular[r];
    }
}

/// Indices of the dofs moving `body`: the 6 base dofs, then one per joint of its support.
#[inline]
fn support_dofs<'a>(model: &'a Model, body: usize) -> impl Iterator<Item = usize> + 'a {
    let joints = model.bodies()[body].support.iter().skip(1).filter_map(move |&b| model.bodies()[b].joint);
    (0..6).chain(joints.map(move |j| model.joints()[j].idx_v))
}

/// Jacobian of frame `frame` (6 x nv, linear rows first) in the requested coordinates.
///
/// Needs [`compute_joint_jacobians`] and [`update_frame_placements`] (or [`compute_all_terms`])
/// for the current q. Columns of dofs that do not move the frame are zero.
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    frame: usize,
    reference: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) -> Result<()> {
    if out.ncols() != model.nv() {
        return Err(ModelError::Dimension {
            what: "frame Jacobian output columns",
            expected: model.nv(),
            got: out.ncols(),
            layout: model.v_layout(),
        });
    }
    let f = model.frames().get(frame).ok_or_else(|| ModelError::UnknownFrame {
        name: format!("#{frame}"),
        valid: model.frame_names(),
    })?;
    out.fill(0.0);
    let o_m_f = &data.o_m_f[frame];
    let p = o_m_f.translation;
    let rt = o_m_f.rotation.transpose();
    for k in support_dofs(model, f.body) {
        let lin = Vector3::new(data.joint_jacobians[(0, k)], data.joint_jacobians[(1, k)], data.joint_jacobians[(2, k)]);
        let ang = Vector3::new(data.joint_jacobians[(3, k)], data.joint_jacobians[(4, k)], data.joint_jacobians[(5, k)]);
        let col = match reference {
            ReferenceFrame::World => Motion::new(lin, ang),
            ReferenceFrame::LocalWorldAligned => Motion::new(lin + ang.cross(&p), ang),
            ReferenceFrame::Local => Motion::new(rt * (lin + ang.cross(&p)), rt * ang),
        };
        set_column(out, k, &col);
    }
    Ok(())
}

/// Twist of frame `frame` from the last [`forward_kinematics_velocity`], in the requested coordinates
/// (`World` gives the spatial twist at the world origin).
pub fn frame_velocity(model: &Model, data: &Data, frame: usize, reference: ReferenceFrame) -> Motion {
    let f = &model.frames()[frame];
    let local = f.placement.act_inv_motion(&data.v[f.body]);
    express(&data.o_m_f[frame], &local, reference)
}

fn express(o_m_f: &SE3, local: &Motion, reference: ReferenceFrame) -> Motion {
    match reference {
        ReferenceFrame::Local => *local,
        ReferenceFrame::LocalWorldAligned => {
            Motion::new(o_m_f.rotation * local.linear, o_m_f.rotation * local.angular)
        }
        ReferenceFrame::World => o_m_f.act_motion(local),
    }
}

/// Classical acceleration of frame `frame` at zero generalized acceleration: `Jdot v`, with the
/// linear part the second time derivative of the frame origin (`a + w x v`).
///
/// In `LocalWorldAligned` coordinates this is exactly `d/dt (J v)` for `vdot = 0` with `J` from
/// [`frame_jacobian`], so that `xddot = J vdot + Jdot v`. Needs [`forward_kinematics_velocity`]
/// and [`update_frame_placements`]. `World` is not meaningful for a classical acceleration and is
/// treated as `LocalWorldAligned`.
pub fn frame_classical_acceleration(model: &Model, data: &Data, frame: usize, reference: ReferenceFrame) -> Motion {
    let f = &model.frames()[frame];
    let v = f.placement.act_inv_motion(&data.v[f.body]);
    let a = f.placement.act_inv_motion(&data.a_bias[f.body]);
    let local = Motion::new(a.linear + v.angular.cross(&v.linear), a.angular);
    match reference {
        ReferenceFrame::Local => local,
        _ => {
            let r = &data.o_m_f[frame].rotation;
            Motion::new(r * local.linear, r * local.angular)
        }
    }
}

/// Spatial gravity acceleration `-g` seen by body i (in its frame), from its world placement.
#[inline]
fn gravity_acceleration(model: &Model, o_m_i: &SE3) -> Motion {
    Motion::new(o_m_i.rotation.transpose() * (-model.gravity), Vector3::zeros())
}

/// Backward pass of RNEA: projects `data.f` onto the joints into `out`, accumulating forces to
/// parents (consumes `data.f`).
fn backward_pass(model: &Model, li_m_i: &[SE3], f: &mut [Force], out: &mut DVector<f64>) {
    for joint in model.joints().iter().rev() {
        let i = joint.body;
        out[joint.idx_v] = joint.motion_subspace().dot(&f[i]);
        let parent = model.bodies()[i].parent.unwrap_or(0);
        let fp = li_m_i[i].act_force(&f[i]);
        f[parent] = f[parent].add(&fp);
    }
    let f0 = &f[0];
    for r in 0..3 {
        out[r] = f0.linear[r];
        out[r + 3] = f0.angular[r];
    }
}

/// Recursive Newton-Euler algorithm: inverse dynamics `tau = M(q) a + C(q, v) v + g(q)`,
/// returned in `data.tau` (the first six entries are the base wrench in the base frame).
pub fn rnea<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &DVector<f64>,
    v: &DVector<f64>,
    a: &DVector<f64>,
) -> Result<&'d DVector<f64>> {
    check_q(model, q)?;
    check_v(model, v, "v")?;
    check_v(model, a, "a")?;
    placements(model, data, q);
    data.v[0] = base_motion(v);
    data.a[0] = base_motion(a).add(&gravity_acceleration(model, &data.o_m_i[0]));
    for joint in model.joints() {
        let i = joint.body;
        let parent = model.bodies()[i].parent.unwrap_or(0);
        let s = joint.motion_subspace();
        let vj = s.scale(v[joint.idx_v]);
        let li = data.li_m_i[i];
        let vi = li.act_inv_motion(&data.v[parent]).add(&vj);
        data.a[i] = li.act_inv_motion(&data.a[parent]).add(&s.scale(a[joint.idx_v])).add(&vi.cross_motion(&vj));
        data.v[i] = vi;
    }
    body_forces(model, data);
    backward_pass(model, &data.li_m_i, &mut data.f, &mut data.tau);
    Ok(&data.tau)
}

/// `f_i = I_i a_i + v_i x* I_i v_i` for every body.
#[inline]
fn body_forces(model: &Model, data: &mut Data) {
    for (i, body) in model.bodies().iter().enumerate() {
        let y = &body.inertia;
        data.f[i] = y.mul_motion(&data.a[i]).add(&data.v[i].cross_force(&y.mul_motion(&data.v[i])));
    }
}

/// Nonlinear effects `h(q, v) = C(q, v) v + g(q)` into `data.nle` (RNEA with zero acceleration).
pub fn nonlinear_effects<'d>(model: &Model, data: &'d mut Data, q: &DVector<f64>, v: &DVector<f64>) -> Result<&'d DVector<f64>> {
    forward_kinematics_velocity(model, data, q, v)?;
    nle_from_kinematics(model, data);
    Ok(&data.nle)
}

/// `h` from the twists and bias accelerations already in `data`.
fn nle_from_kinematics(model: &Model, data: &mut Data) {
    for i in 0..model.bodies().len() {
        data.a[i] = data.a_bias[i].add(&gravity_acceleration(model, &data.o_m_i[i]));
    }
    body_forces(model, data);
    backward_pass(model, &data.li_m_i, &mut data.f, &mut data.nle);
}

/// Generalized gravity `g(q)` into `data.gravity`.
pub fn generalized_gravity<'d>(model: &Model, data: &'d mut Data, q: &DVector<f64>) -> Result<&'d DVector<f64>> {
    forward_kinematics(model, data, q)?;
    gravity_from_kinematics(model, data);
    Ok(&data.gravity)
}

fn gravity_from_kinematics(model: &Model, data: &mut Data) {
    for (i, body) in model.bodies().iter().enumerate() {
        data.f[i] = body.inertia.mul_motion(&gravity_acceleration(model, &data.o_m_i[i]));
    }
    backward_pass(model, &data.li_m_i, &mut data.f, &mut data.gravity);
}

/// Composite rigid-body algorithm: the joint-space inertia matrix `M(q)` into
/// `data.mass_matrix` (both triangles filled).
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &DVector<f64>) -> Result<&'d nalgebra::DMatrix<f64>> {
    forward_kinematics(model, data, q)?;
    crba_from_kinematics(model, data);
    Ok(&data.mass_matrix)
}

fn crba_from_kinematics(model: &Model, data: &mut Data) {
    let bodies = model.bodies();
    for (i, b) in bodies.iter().enumerate() {
        data.ycrb[i] = b.inertia;
    }
    for joint in model.joints().iter().rev() {
        let i = joint.body;
        let parent = bodies[i].parent.unwrap_or(0);
        let moved = data.li_m_i[i].act_inertia(&data.ycrb[i]);
        data.ycrb[parent].add_assign(&moved);
    }
    let m = &mut data.mass_matrix;
    for joint in model.joints() {
        let i = joint.body;
        let col = joint.idx_v;
        let mut force = data.ycrb[i].mul_motion(&joint.motion_subspace());
        m[(col, col)] = joint.motion_subspace().dot(&force);
        let mut j = i;
        while let Some(parent) = bodies[j].parent {
            force = data.li_m_i[j].act_force(&force);
            j = parent;
            if let Some(pj) = bodies[j].joint {
                let row = model.joints()[pj].idx_v;
                let value = model.joints()[pj].motion_subspace().dot(&force);
                m[(row, col)] = value;
                m[(col, row)] = value;
            }
        }
        // `force` is now in the base frame: the base rows of this column.
        for r in 0..3 {
            m[(r, col)] = force.linear[r];
            m[(r + 3, col)] = force.angular[r];
            m[(col, r)] = force.linear[r];
            m[(col, r + 3)] = force.angular[r];
        }
    }
    let base = data.ycrb[0].matrix();
    m.fixed_view_mut::<6, 6>(0, 0).copy_from(&base);
    // Entries coupling dofs on different branches are never written: they stay at the zero
    // they were allocated with.
}

/// Centre of mass of the robot and of every subtree (`data.com`, `data.subtree_com`), from the
/// body placements of the last forward kinematics.
fn com_from_kinematics(model: &Model, data: &mut Data) {
    for (i, b) in model.bodies().iter().enumerate() {
        data.subtree_mass[i] = b.inertia.mass;
        data.subtree_com[i] = data.o_m_i[i].act_point(&b.inertia.lever) * b.inertia.mass;
    }
    for joint in model.joints().iter().rev() {
        let i = joint.body;
        let parent = model.bodies()[i].parent.unwrap_or(0);
        data.subtree_mass[parent] += data.subtree_mass[i];
        let moment = data.subtree_com[i];
        data.subtree_com[parent] += moment;
    }
    for i in 0..model.bodies().len() {
        let m = data.subtree_mass[i];
        data.subtree_com[i] = if m > 0.0 { data.subtree_com[i] / m } else { data.o_m_i[i].translation };
    }
    data.com = data.subtree_com[0];
}

/// Centre of mass in the world frame, m.
pub fn center_of_mass(model: &Model, data: &mut Data, q: &DVector<f64>) -> Result<Vector3<f64>> {
    forward_kinematics(model, data, q)?;
    com_from_kinematics(model, data);
    Ok(data.com)
}

/// Jacobian of the centre of mass (3 x nv, world frame) into `data.com_jacobian`.
pub fn jacobian_center_of_mass<'d>(model: &Model, data: &'d mut Data, q: &DVector<f64>) -> Result<&'d nalgebra::Matrix3xX<f64>> {
    forward_kinematics(model, data, q)?;
    com_from_kinematics(model, data);
    compute_joint_jacobians(model, data);
    com_jacobian_from_kinematics(model, data);
    Ok(&data.com_jacobian)
}

fn com_jacobian_from_kinematics(model: &Model, data: &mut Data) {
    let total = data.subtree_mass[0];
    let column = |data: &mut Data, k: usize, body: usize| {
        let jj = &data.joint_jacobians;
        let lin = Vector3::new(jj[(0, k)], jj[(1, k)], jj[(2, k)]);
        let ang = Vector3::new(jj[(3, k)], jj[(4, k)], jj[(5, k)]);
        let share = if total > 0.0 { data.subtree_mass[body] / total } else { 0.0 };
        let c = (lin + ang.cross(&data.subtree_com[body])) * share;
        for r in 0..3 {
            data.com_jacobian[(r, k)] = c[r];
        }
    };
    for k in 0..6 {
        column(data, k, 0);
    }
    for joint in model.joints() {
        column(data, joint.idx_v, joint.body);
    }
}

/// Everything one whole-body control tick needs, in one pass (Pinocchio's `computeAllTerms`):
/// body and frame placements, twists, bias accelerations, joint Jacobians, `M`, `h`, `g`, the
/// centre of mass and its Jacobian.
pub fn compute_all_terms(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) -> Result<()> {
    forward_kinematics_velocity(model, data, q, v)?;
    update_frame_placements(model, data);
    compute_joint_jacobians(model, data);
    crba_from_kinematics(model, data);
    nle_from_kinematics(model, data);
    gravity_from_kinematics(model, data);
    com_from_kinematics(model, data);
    com_jacobian_from_kinematics(model, data);
    Ok(())
}

/// Kinetic energy `1/2 v' M v` summed over bodies, J.
pub fn kinetic_energy(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) -> Result<f64> {
    forward_kinematics_velocity(model, data, q, v)?;
    Ok(model.bodies().iter().enumerate().map(|(i, b)| b.inertia.kinetic_energy(&data.v[i])).sum())
}

/// `out = q (+) v dt` on the configuration manifold: the base moves along the exponential of its
/// body twist (as Pinocchio's `integrate`), joints add `v dt`. The quaternion stays unit.
pub fn integrate(model: &Model, q: &DVector<f64>, v: &DVector<f64>, dt: f64, out: &mut DVector<f64>) -> Result<()> {
    check_q(model, q)?;
    check_v(model, v, "v")?;
    check_q(model, out)?;
    let base = base_placement(q);
    let step = exp6(&base_motion(v).scale(dt));
    let next = base.compose(&step);
    let quat = quaternion_from_matrix(&next.rotation);
    out[0] = next.translation.x;
    out[1] = next.translation.y;
    out[2] = next.translation.z;
    // Keep the quaternion in the hemisphere of the input so trajectories are continuous.
    let sign = if quat.w * q[6] + quat.i * q[3] + quat.j * q[4] + quat.k * q[5] < 0.0 { -1.0 } else { 1.0 };
    out[3] = sign * quat.i;
    out[4] = sign * quat.j;
    out[5] = sign * quat.k;
    out[6] = sign * quat.w;
    for joint in model.joints() {
        out[joint.idx_q] = q[joint.idx_q] + v[joint.idx_v] * dt;
    }
    Ok(())
}

/// `out = q1 (-) q0`: the velocity that [`integrate`] turns `q0` into `q1` in unit time.
pub fn difference(model: &Model, q0: &DVector<f64>, q1: &DVector<f64>, out: &mut DVector<f64>) -> Result<()> {
    check_q(model, q0)?;
    check_q(model, q1)?;
    check_v(model, out, "difference output")?;
    let rel = base_placement(q0).inverse().compose(&base_placement(q1));
    let m = log6(&rel);
    for r in 0..3 {
        out[r] = m.linear[r];
        out[r + 3] = m.angular[r];
    }
    for joint in model.joints() {
        out[joint.idx_v] = q1[joint.idx_q] - q0[joint.idx_q];
    }
    Ok(())
}

/// Rotation matrix of the base in `q` (for readers of projected gravity and heading).
pub fn base_rotation(q: &DVector<f64>) -> Matrix3<f64> {
    base_placement(q).rotation
}
