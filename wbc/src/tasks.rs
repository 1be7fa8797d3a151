//! Tasks: each produces its own rows `A x = b` (over the physical variables of the
//! [`Layout`]) and knows nothing of where the formulation places it. The weighted QP adds
//! `w ||A x - b||^2`; the hierarchical QP gives each level its tasks.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use wqm_models::{
    spatial::{log3, skew},
    Robot,
};

use crate::kinematics::TickData;
use crate::layout::Layout;
use crate::plan::{yaw_of, Planner, References};
use crate::settings::WbcSettings;
use crate::skid::Skid;

/// Number of tasks.
pub const N_TASKS: usize = 10;

/// The tasks of the controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskKind {
    /// 6D EE pose: PD on position error and rotation log, plus the reference's feed-forward.
    EePose,
    /// Trunk roll, pitch (toward level) and height above the ground.
    TrunkPosture,
    /// Trunk x, y and yaw toward the planner's reference (driving).
    Drive,
    /// Arm joints toward the stow pose.
    ArmStow,
    /// Wheel centres toward their stand-pose x, y in the base frame.
    WheelPlacement,
    /// Non-wheel joints toward the stand pose (regularisation).
    Posture,
    /// Contact forces toward an even share of the weight (regularisation).
    ContactForce,
    /// Joint torques toward zero (regularisation).
    Torque,
    /// Wheel speeds toward the skid-steering references while the contacts slide (rows of
    /// zeros while they roll).
    WheelSpin,
    /// Horizontal centre-of-mass acceleration (the contact forces' sum over the mass) toward
    /// the centroid of the wheels in contact.
    Com,
}

impl TaskKind {
    /// All tasks, in the order of [`crate::settings::TASK_NAMES`].
    pub const ALL: [TaskKind; N_TASKS] = [
        TaskKind::EePose,
        TaskKind::TrunkPosture,
        TaskKind::Drive,
        TaskKind::ArmStow,
        TaskKind::WheelPlacement,
        TaskKind::Posture,
        TaskKind::ContactForce,
        TaskKind::Torque,
        TaskKind::WheelSpin,
        TaskKind::Com,
    ];

    /// The name used in settings and status.
    pub fn name(self) -> &'static str {
        crate::settings::TASK_NAMES[self as usize]
    }

    /// The task of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|t| t.name() == name)
    }

    /// Number of rows.
    pub fn dim(self, robot: &Robot) -> usize {
        let nc = robot.ids.wheel.len();
        match self {
            TaskKind::EePose => 6,
            TaskKind::TrunkPosture => 3,
            TaskKind::Drive => 3,
            TaskKind::ArmStow => robot.ids.arm.len(),
            TaskKind::WheelPlacement => 2 * nc,
            TaskKind::Posture => robot.ids.non_wheel.len(),
            TaskKind::ContactForce => 3 * nc,
            TaskKind::Torque => robot.model.joints().len(),
            TaskKind::WheelSpin => nc,
            TaskKind::Com => 2,
        }
    }

    /// The weight in the weighted QP before the phase scale.
    pub fn weight(self, s: &WbcSettings) -> f64 {
        match self {
            TaskKind::EePose => s.ee.weight,
            TaskKind::TrunkPosture => s.trunk.weight,
            TaskKind::Drive => s.drive.weight,
            TaskKind::ArmStow => s.arm_stow.weight,
            TaskKind::WheelPlacement => s.wheel_placement.weight,
            TaskKind::Posture => s.posture.weight,
            TaskKind::ContactForce => s.contact.force_weight,
            TaskKind::Torque => s.torque.weight,
            TaskKind::WheelSpin => s.skid.spin_weight,
            TaskKind::Com => s.com.weight,
        }
    }

    /// The phase scale in [0, 1]: for the EE task `(1 - D - a) / (1 - a)` and for the arm stow
    /// `(D - a) / (1 - a)`, floored at 0, with `a = hqp.activation_min`; 1 for the others. The
    /// offset makes a task's weight reach exactly zero while its phase is still small: the
    /// stow task's error is large in the manipulation phase (the arm is out), and even the
    /// seed's D(0) = 0.007 times that error would pull the EE off its target.
    pub fn phase_scale(self, r: &References, activation_min: f64) -> f64 {
        let ramp = |x: f64| ((x - activation_min) / (1.0 - activation_min)).max(0.0);
        match self {
            TaskKind::EePose => ramp(1.0 - r.phase_d),
            TaskKind::ArmStow => ramp(r.phase_d),
            _ => 1.0,
        }
    }
}

/// Which dofs can move which: dof `a` and dof `b` interact (a nonzero of `M`) when the body of
/// one is in the support of the other's.
#[derive(Clone, Debug)]
pub struct Structure {
    /// For each dof, its body.
    dof_body: Vec<usize>,
    /// For each body, its support (ancestors and itself).
    support: Vec<Vec<usize>>,
    /// Body of each contact's wheel.
    wheel_body: Vec<usize>,
}

impl Structure {
    /// From the robot's tree.
    pub fn new(robot: &Robot) -> Self {
        let model = &robot.model;
        let mut dof_body = vec![0; model.nv()];
        for j in model.joints() {
            dof_body[j.idx_v] = j.body;
        }
        Self {
            dof_body,
            support: model.bodies().iter().map(|b| b.support.clone()).collect(),
            wheel_body: robot.ids.wheel.iter().map(|&w| model.joints()[w].body).collect(),
        }
    }

    /// Dof `a` moves body `body` (a is in its support chain).
    pub fn dof_moves(&self, a: usize, body: usize) -> bool {
        self.support[body].contains(&self.dof_body[a])
    }

    /// `M[a, b]` can be nonzero.
    pub fn dofs_interact(&self, a: usize, b: usize) -> bool {
        self.dof_moves(a, self.dof_body[b]) || self.dof_moves(b, self.dof_body[a])
    }

    /// Dof `a` moves contact `i`'s wheel.
    pub fn dof_moves_contact(&self, a: usize, i: usize) -> bool {
        self.dof_moves(a, self.wheel_body[i])
    }

    /// Columns (physical layout) a torque row of dof `j` can touch: `M[j, :]` and `J_c[:, j]'`.
    pub fn torque_row_columns(&self, layout: &Layout, j: usize) -> Vec<bool> {
        let mut cols = vec![false; layout.n()];
        for b in layout.vdot() {
            cols[b] = self.dofs_interact(j, b);
        }
        for i in 0..layout.n_contacts() {
            for c in layout.force(i) {
                cols[c] = self.dof_moves_contact(j, i);
            }
        }
        cols
    }

    /// Columns of a frame-Jacobian row of a frame on `body`.
    pub fn frame_columns(&self, layout: &Layout, body: usize) -> Vec<bool> {
        let mut cols = vec![false; layout.n()];
        for a in layout.vdot() {
            cols[a] = self.dof_moves(a, body);
        }
        cols
    }
}

/// Robot-side constants the tasks need, resolved once.
#[derive(Clone, Debug)]
pub struct TaskConstants {
    /// Stow pose of the arm joints (arm group order), rad.
    pub arm_stow: Vec<f64>,
    /// Stand pose of the non-wheel joints (`ids.non_wheel` order), rad.
    pub posture: Vec<f64>,
    /// Stand-pose wheel centres in the base frame (wheel order), m.
    pub wheel_nominal: Vec<Vector3<f64>>,
    /// Robot weight, N.
    pub weight_n: f64,
    /// EE orientation in the base frame at the stand pose.
    pub ee_in_base: nalgebra::Matrix3<f64>,
    /// Centre of mass less the mean of the wheel centres at the stand pose, in the base frame
    /// (the centre-of-mass task's reference offset: zero error standing), m.
    pub com_offset: Vector3<f64>,
}

impl TaskConstants {
    /// From the robot's `stand` and `stow` poses.
    pub fn new(robot: &Robot) -> Result<Self, crate::WbcError> {
        let model = &robot.model;
        let stand = robot.pose_q("stand")?;
        let stow = robot.pose_q("stow")?;
        let mut data = wqm_models::Data::new(model);
        wqm_models::forward_kinematics(model, &mut data, &stand)?;
        wqm_models::update_frame_placements(model, &mut data);
        let base = data.o_m_f[robot.ids.base_frame];
        let wheel_nominal: Vec<Vector3<f64>> = robot
            .ids
            .wheel_centers
            .iter()
            .map(|&f| base.inverse().act_point(&data.o_m_f[f].translation))
            .collect();
        let com = wqm_models::center_of_mass(model, &mut data, &stand)?;
        let mean_wheel = wheel_nominal.iter().sum::<Vector3<f64>>() / wheel_nominal.len().max(1) as f64;
        let com_offset = base.inverse().act_point(&com) - mean_wheel;
        Ok(Self {
            arm_stow: robot.ids.arm.iter().map(|&j| stow[model.joints()[j].idx_q]).collect(),
            posture: robot.ids.non_wheel.iter().map(|&j| stand[model.joints()[j].idx_q]).collect(),
            wheel_nominal,
            weight_n: model.total_mass() * model.gravity.norm(),
            ee_in_base: base.rotation.transpose() * data.o_m_f[robot.ids.ee_frame].rotation,
            com_offset,
        })
    }
}

/// Structural column pattern of a task's rows (physical layout).
pub fn task_columns(kind: TaskKind, robot: &Robot, st: &Structure, layout: &Layout) -> Vec<Vec<bool>> {
    let model = &robot.model;
    let n = layout.n();
    let single = |col: usize| {
        let mut c = vec![false; n];
        c[col] = true;
        c
    };
    match kind {
        TaskKind::EePose => {
            let body = model.frames()[robot.ids.ee_frame].body;
            vec![st.frame_columns(layout, body); 6]
        }
        TaskKind::TrunkPosture | TaskKind::Drive => vec![st.frame_columns(layout, 0); 3],
        TaskKind::ArmStow => robot.ids.arm.iter().map(|&j| single(model.joints()[j].idx_v)).collect(),
        TaskKind::WheelPlacement => {
            let mut rows = Vec::new();
            for &f in &robot.ids.wheel_centers {
                let c = st.frame_columns(layout, model.frames()[f].body);
                rows.push(c.clone());
                rows.push(c);
            }
            rows
        }
        TaskKind::Posture => robot.ids.non_wheel.iter().map(|&j| single(model.joints()[j].idx_v)).collect(),
        TaskKind::ContactForce => layout.forces().map(single).collect(),
        TaskKind::Torque => model.joints().iter().map(|j| st.torque_row_columns(layout, j.idx_v)).collect(),
        TaskKind::WheelSpin => robot.ids.wheel.iter().map(|&j| single(model.joints()[j].idx_v)).collect(),
        TaskKind::Com => (0..2)
            .map(|axis| {
                let mut c = vec![false; n];
                for i in 0..layout.n_contacts() {
                    c[layout.force(i).start + axis] = true;
                }
                c
            })
            .collect(),
    }
}

/// Writes the torque row of dof `j` (`tau_j = row x + h_j`, so `row = [M_j, -J_c,j']`) through
/// `put(column, value)` (physical columns) and returns `h_j`. Wheels out of contact contribute
/// zeros.
pub fn torque_row(tick: &TickData, layout: &Layout, j: usize, mut put: impl FnMut(usize, f64)) -> f64 {
    let m = &tick.data.mass_matrix;
    for b in layout.vdot() {
        put(b, m[(j, b)]);
    }
    for (i, c) in tick.contacts.iter().enumerate() {
        for (axis, col) in layout.force(i).enumerate() {
            put(col, if c.active { -c.jacobian[(axis, j)] } else { 0.0 });
        }
    }
    tick.data.nle[j]
}

/// Everything a task reads.
pub struct TaskInput<'a> {
    /// The robot.
    pub robot: &'a Robot,
    /// The settings.
    pub settings: &'a WbcSettings,
    /// This tick's model quantities.
    pub tick: &'a TickData,
    /// This tick's references.
    pub refs: &'a References,
    /// Constants.
    pub constants: &'a TaskConstants,
    /// The layout of the physical variables.
    pub layout: &'a Layout,
    /// Skid steering this tick.
    pub skid: &'a Skid,
}

fn set_frame_rows(a: &mut DMatrix<f64>, row0: usize, jac: &nalgebra::Matrix6xX<f64>, rows: &[usize]) {
    for (k, &r) in rows.iter().enumerate() {
        for c in 0..jac.ncols() {
            a[(row0 + k, c)] = jac[(r, c)];
        }
    }
}

/// Writes task `kind`'s rows into `a[row0.., :]` and `b[row0..]` (the other columns of those
/// rows are zeroed first).
pub fn fill_task(kind: TaskKind, inp: &TaskInput<'_>, row0: usize, a: &mut DMatrix<f64>, b: &mut DVector<f64>) {
    let dim = kind.dim(inp.robot);
    a.rows_mut(row0, dim).fill(0.0);
    let s = inp.settings;
    let t = inp.tick;
    let r = inp.refs;
    let model = &inp.robot.model;
    match kind {
        TaskKind::EePose => {
            let ee = &t.ee;
            let p = ee.world_from_frame.translation;
            let e_lin = Planner::clip(r.ee_target.translation - p, s.ee.max_error_m);
            let e_ang = Planner::clip(log3(&(r.ee_target.rotation * ee.world_from_frame.rotation.transpose())), s.ee.max_error_rad);
            set_frame_rows(a, row0, &ee.jacobian, &[0, 1, 2, 3, 4, 5]);
            for k in 0..3 {
                b[row0 + k] = r.ee_acceleration[k] + s.ee.kp_lin * e_lin[k] + s.ee.kd_lin * (r.ee_velocity[k] - ee.twist[k])
                    - ee.bias[k];
                b[row0 + 3 + k] = r.ee_acceleration[3 + k]
                    + s.ee.kp_ang * e_ang[k]
                    + s.ee.kd_ang * (r.ee_velocity[3 + k] - ee.twist[3 + k])
                    - ee.bias[3 + k];
            }
        }
        TaskKind::TrunkPosture => {
            let base = &t.base;
            let rot = base.world_from_frame.rotation;
            let yaw = yaw_of(&rot);
            let level = Matrix3::new(yaw.cos(), -yaw.sin(), 0.0, yaw.sin(), yaw.cos(), 0.0, 0.0, 0.0, 1.0);
            let e_ang = log3(&(level * rot.transpose()));
            let z_ref = r.ground_z + s.trunk.height_m;
            set_frame_rows(a, row0, &base.jacobian, &[2, 3, 4]);
            b[row0] = s.trunk.kp_height * (z_ref - base.world_from_frame.translation.z) - s.trunk.kd_height * base.twist[2]
                - base.bias[2];
            for k in 0..2 {
                b[row0 + 1 + k] = s.trunk.kp_rot * e_ang[k] - s.trunk.kd_rot * base.twist[3 + k] - base.bias[3 + k];
            }
        }
        TaskKind::Drive if inp.skid.sliding => {
            // The sliding contacts' friction moves and turns the trunk, with the wheel speeds.
            // (Measured: keeping the yaw row as a damping toward the turn's yaw rate makes the
            // quarter-turn and half-turn tests fall.)
            b.rows_mut(row0, dim).fill(0.0);
        }
        TaskKind::Drive => {
            let base = &t.base;
            let p = base.world_from_frame.translation;
            let e = Planner::clip(Vector3::new(r.trunk_xy.x - p.x, r.trunk_xy.y - p.y, 0.0), s.drive.max_error_m);
            let yaw = yaw_of(&base.world_from_frame.rotation);
            set_frame_rows(a, row0, &base.jacobian, &[0, 1, 5]);
            for k in 0..2 {
                b[row0 + k] =
                    s.drive.kp_xy * e[k] + s.drive.kd_xy * (r.trunk_velocity_xy[k] - base.twist[k]) - base.bias[k];
            }
            let e_yaw = (r.trunk_yaw - yaw).clamp(-s.drive.max_yaw_error_rad, s.drive.max_yaw_error_rad);
            b[row0 + 2] = s.drive.kp_yaw * e_yaw + s.drive.kd_yaw * (r.trunk_yaw_rate - base.twist[5]) - base.bias[5];

        }
        TaskKind::ArmStow => {
            for (k, &j) in inp.robot.ids.arm.iter().enumerate() {
                let jt = &model.joints()[j];
                a[(row0 + k, jt.idx_v)] = 1.0;
                b[row0 + k] = s.arm_stow.kp * (inp.constants.arm_stow[k] - t.q[jt.idx_q]) - s.arm_stow.kd * t.v[jt.idx_v];
            }
        }
        TaskKind::WheelPlacement => {
            // e = T - rel with T = R n the target and rel the wheel centre from the trunk
            // (world-aligned). With the target turning with the trunk, e' = w x T - rel' and
            // e'' = alpha x T + w x (w x T) - rel''; alpha = J_ang vdot + bias_ang, and
            // -(alpha x T) = [T]x alpha goes to the left: rel'' + [T]x alpha = PD + w x (w x T).
            let base = &t.base;
            let pb = base.world_from_frame.translation;
            let w = Vector3::new(base.twist[3], base.twist[4], base.twist[5]);
            let bias_ang = Vector3::new(base.bias[3], base.bias[4], base.bias[5]);
            let wp = &s.wheel_placement;
            for (i, wc) in t.wheel_centers.iter().enumerate() {
                let target = base.world_from_frame.rotation * inp.constants.wheel_nominal[i];
                let rel = wc.world_from_frame.translation - pb;
                let (tx, target_v, target_a) = if wp.rotating_target {
                    (skew(&target), w.cross(&target), w.cross(&w.cross(&target)) - skew(&target) * bias_ang)
                } else {
                    (Matrix3::zeros(), Vector3::zeros(), Vector3::zeros())
                };
                for k in 0..2 {
                    let row = row0 + 2 * i + k;
                    for c in 0..wc.jacobian.ncols() {
                        let turn = tx[(k, 0)] * base.jacobian[(3, c)] + tx[(k, 1)] * base.jacobian[(4, c)] + tx[(k, 2)] * base.jacobian[(5, c)];
                        a[(row, c)] = wc.jacobian[(k, c)] - base.jacobian[(k, c)] + turn;
                    }
                    let rel_v = wc.twist[k] - base.twist[k];
                    b[row] = wp.kp * (target[k] - rel[k]) + wp.kd * (target_v[k] - rel_v) + target_a[k] - (wc.bias[k] - base.bias[k]);
                }
            }
        }
        TaskKind::Posture => {
            for (k, &j) in inp.robot.ids.non_wheel.iter().enumerate() {
                let jt = &model.joints()[j];
                a[(row0 + k, jt.idx_v)] = 1.0;
                b[row0 + k] = s.posture.kp * (inp.constants.posture[k] - t.q[jt.idx_q]) - s.posture.kd * t.v[jt.idx_v];
            }
        }
        TaskKind::ContactForce => {
            let active = t.contacts.iter().filter(|c| c.active).count().max(1) as f64;
            for (i, c) in t.contacts.iter().enumerate() {
                for (axis, col) in inp.layout.force(i).enumerate() {
                    a[(row0 + 3 * i + axis, col)] = 1.0;
                    b[row0 + 3 * i + axis] = if axis == 2 && c.active { inp.constants.weight_n / active } else { 0.0 };
                }
            }
        }
        TaskKind::Torque => {
            for (k, jt) in model.joints().iter().enumerate() {
                let row = row0 + k;
                let h = torque_row(t, inp.layout, jt.idx_v, |c, v| a[(row, c)] = v);
                b[row] = -h;
            }
        }
        TaskKind::Com => {
            // m c'' = sum f + m g: the horizontal rows are the forces' sum over the mass.
            let n_active = t.contacts.iter().filter(|c| c.active).count();
            if n_active == 0 {
                b.rows_mut(row0, dim).fill(0.0);
                return;
            }
            let mut centroid = Vector3::zeros();
            let mut centre_velocity = Vector3::zeros();
            for (c, wc) in t.contacts.iter().zip(&t.wheel_centers) {
                if c.active {
                    centroid += c.point;
                    centre_velocity += Vector3::new(wc.twist[0], wc.twist[1], wc.twist[2]);
                }
            }
            centroid /= n_active as f64;
            centre_velocity /= n_active as f64;
            // The stand pose's offset, turned with the trunk's yaw.
            let yaw = yaw_of(&t.base.world_from_frame.rotation);
            let off = inp.constants.com_offset;
            centroid.x += yaw.cos() * off.x - yaw.sin() * off.y;
            centroid.y += yaw.sin() * off.x + yaw.cos() * off.y;
            let com = t.data.com;
            let com_velocity = &t.data.com_jacobian * &t.v;
            let e = Vector3::new(centroid.x - com.x, centroid.y - com.y, 0.0);
            let beyond = (1.0 - s.com.deadband_m / e.norm().max(1e-12)).max(0.0);
            let e = Planner::clip(e * beyond, s.com.max_error_m);
            let inv_m = 1.0 / model.total_mass();
            for axis in 0..2 {
                for i in 0..inp.layout.n_contacts() {
                    a[(row0 + axis, inp.layout.force(i).start + axis)] = inv_m;
                }
                b[row0 + axis] = s.com.kp * e[axis] + s.com.kd * (centre_velocity[axis] - com_velocity[axis]);
            }
        }
        TaskKind::WheelSpin => {
            for (i, &j) in inp.robot.ids.wheel.iter().enumerate() {
                let jt = &model.joints()[j];
                let slides = inp.skid.slides[i];
                a[(row0 + i, jt.idx_v)] = if slides { 1.0 } else { 0.0 };
                b[row0 + i] = if slides { s.skid.spin_gain * (inp.skid.wheel_speed_ref[i] - t.v[jt.idx_v]) } else { 0.0 };
            }
        }
    }
}
