//! Stage 1 of a tick, "measure": the model quantities every task and constraint reads, computed
//! once per tick into preallocated buffers.

use nalgebra::{DVector, Matrix3, Matrix3xX, Matrix6xX, Vector3, Vector6};
use wqm_models::{
    compute_all_terms, frame_classical_acceleration, frame_jacobian, frame_velocity, spatial::skew, Data, FrameKind,
    ReferenceFrame, Robot, SE3,
};

use crate::error::WbcError;

/// A frame's placement, world-aligned Jacobian, classical bias `Jdot v` and twist.
#[derive(Clone, Debug)]
pub struct FrameKin {
    /// Model frame id.
    pub frame: usize,
    /// Placement in the world.
    pub world_from_frame: SE3,
    /// 6 x nv Jacobian, `LocalWorldAligned` (linear rows first).
    pub jacobian: Matrix6xX<f64>,
    /// Classical `Jdot v` (linear, angular), world-aligned.
    pub bias: Vector6<f64>,
    /// Twist (linear, angular), world-aligned.
    pub twist: Vector6<f64>,
}

impl FrameKin {
    fn new(frame: usize, nv: usize) -> Self {
        Self {
            frame,
            world_from_frame: SE3::identity(),
            jacobian: Matrix6xX::zeros(nv),
            bias: Vector6::zeros(),
            twist: Vector6::zeros(),
        }
    }

    fn update(&mut self, robot: &Robot, data: &Data) -> Result<(), wqm_models::ModelError> {
        let model = &robot.model;
        self.world_from_frame = data.o_m_f[self.frame];
        frame_jacobian(model, data, self.frame, ReferenceFrame::LocalWorldAligned, &mut self.jacobian)?;
        self.bias = frame_classical_acceleration(model, data, self.frame, ReferenceFrame::LocalWorldAligned).to_vector();
        self.twist = frame_velocity(model, data, self.frame, ReferenceFrame::LocalWorldAligned).to_vector();
        Ok(())
    }
}

/// The rolling contact's offset from the wheel centre, world-aligned: the lowest rim point of a
/// wheel of `radius` spinning about the world axis `axis` (-z projected on the wheel plane;
/// straight down when the axle is vertical, a configuration the wqm's legs cannot reach).
pub fn rim_offset(axis: &Vector3<f64>, radius: f64) -> Vector3<f64> {
    let down = Vector3::new(0.0, 0.0, -1.0);
    let in_plane = down - axis * axis.dot(&down);
    let dir = if in_plane.norm() > 1e-6 { in_plane.normalize() } else { down };
    dir * radius
}

/// The rolling contact of one wheel: the point of the wheel rim under the wheel centre.
///
/// With `r_c` from the centre to the lowest point of the rim (in the wheel plane, toward the
/// ground normal `-z`), the velocity of the wheel's material point there is
/// `v_c = v_centre + w_wheel x r_c = (J_lin - [r_c]x J_ang) v = J_c v`. Rolling without slip
/// is `v_c = 0`; at acceleration level, with the contact geometry held for the instant (the
/// contact point is not a material point: it moves along the rim), `J_c vdot + bias_c = 0`
/// with `bias_c = a_centre + alpha_wheel x r_c` from the wheel's classical bias (Bjelonic et
/// al. 2019, "Keep Rollin'"). The spin column of `J_c` carries the longitudinal motion.
#[derive(Clone, Debug)]
pub struct ContactKin {
    /// Wheel body frame (spins with the wheel).
    pub wheel: FrameKin,
    /// Contact point in the world.
    pub point: Vector3<f64>,
    /// 3 x nv Jacobian of the wheel's material point at the contact.
    pub jacobian: Matrix3xX<f64>,
    /// `Jdot_c v` with the contact geometry held.
    pub bias: Vector3<f64>,
    /// Current velocity of the material point at the contact (slip), m/s.
    pub velocity: Vector3<f64>,
    /// Whether the wheel is in contact this tick.
    pub active: bool,
}

/// Everything a tick reads: dynamics, EE, base and wheel contacts.
#[derive(Clone, Debug)]
pub struct TickData {
    /// Model buffers after `compute_all_terms`.
    pub data: Data,
    /// Configuration of this tick.
    pub q: DVector<f64>,
    /// Velocity of this tick.
    pub v: DVector<f64>,
    /// The EE frame.
    pub ee: FrameKin,
    /// The base frame.
    pub base: FrameKin,
    /// Wheel centre frames (non-spinning), in wheel order.
    pub wheel_centers: Vec<FrameKin>,
    /// Wheel contacts, in wheel order.
    pub contacts: Vec<ContactKin>,
}

impl TickData {
    /// Buffers for `robot`.
    pub fn new(robot: &Robot) -> Result<Self, WbcError> {
        let model = &robot.model;
        let nv = model.nv();
        let mut contacts = Vec::new();
        for &w in &robot.ids.wheel {
            let body = model.joints()[w].body;
            let frame = model
                .frames()
                .iter()
                .position(|f| f.body == body && f.kind == FrameKind::Body)
                .ok_or_else(|| WbcError::Structure {
                    what: "wheel body frame",
                    expected: format!("a body frame for wheel joint '{}'", model.joints()[w].name),
                    found: "none".to_string(),
                })?;
            contacts.push(ContactKin {
                wheel: FrameKin::new(frame, nv),
                point: Vector3::zeros(),
                jacobian: Matrix3xX::zeros(nv),
                bias: Vector3::zeros(),
                velocity: Vector3::zeros(),
                active: false,
            });
        }
        Ok(Self {
            data: Data::new(model),
            q: model.neutral(),
            v: DVector::zeros(nv),
            ee: FrameKin::new(robot.ids.ee_frame, nv),
            base: FrameKin::new(robot.ids.base_frame, nv),
            wheel_centers: robot.ids.wheel_centers.iter().map(|&f| FrameKin::new(f, nv)).collect(),
            contacts,
        })
    }

    /// Computes everything for `(q, v)` and the contact flags (wheel order). Allocation-free.
    pub fn update(&mut self, robot: &Robot, q: &DVector<f64>, v: &DVector<f64>, contact: &[bool]) -> Result<(), wqm_models::ModelError> {
        self.q.copy_from(q);
        self.v.copy_from(v);
        compute_all_terms(&robot.model, &mut self.data, &self.q, &self.v)?;
        self.ee.update(robot, &self.data)?;
        self.base.update(robot, &self.data)?;
        for wc in &mut self.wheel_centers {
            wc.update(robot, &self.data)?;
        }
        let radius = robot.spec.wheel_radius_m;
        for (i, c) in self.contacts.iter_mut().enumerate() {
            c.wheel.update(robot, &self.data)?;
            c.active = contact.get(i).copied().unwrap_or(false);
            let centre = c.wheel.world_from_frame.translation;
            let axis = c.wheel.world_from_frame.rotation * robot.model.joints()[robot.ids.wheel[i]].axis;
            let r_c = rim_offset(&axis, radius);
            c.point = centre + r_c;
            let rx: Matrix3<f64> = skew(&r_c);
            let jl = c.wheel.jacobian.fixed_rows::<3>(0);
            let ja = c.wheel.jacobian.fixed_rows::<3>(3);
            // J_c = J_lin - [r_c]x J_ang, column by column (no temporaries).
            for k in 0..jl.ncols() {
                let l = Vector3::new(jl[(0, k)], jl[(1, k)], jl[(2, k)]);
                let a = Vector3::new(ja[(0, k)], ja[(1, k)], ja[(2, k)]);
                let col = l - rx * a;
                c.jacobian[(0, k)] = col.x;
                c.jacobian[(1, k)] = col.y;
                c.jacobian[(2, k)] = col.z;
            }
            let a_lin = c.wheel.bias.fixed_rows::<3>(0).into_owned();
            let a_ang = c.wheel.bias.fixed_rows::<3>(3).into_owned();
            c.bias = a_lin + a_ang.cross(&r_c);
            let v_lin = c.wheel.twist.fixed_rows::<3>(0).into_owned();
            let w = c.wheel.twist.fixed_rows::<3>(3).into_owned();
            c.velocity = v_lin + w.cross(&r_c);
        }
        Ok(())
    }
}
