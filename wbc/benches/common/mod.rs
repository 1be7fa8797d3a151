//! The problem of the `wbc_tick` bench, shared with the `tick_probe` example: the standing
//! robot with four wheel contacts, an EE target 5 cm away, and a state that sways a little each
//! tick so that every tick solves a fresh problem.

use nalgebra::{DVector, Vector3};
use wqm_models::{Controller, EeCommand, Measurement, Robot, SE3};
use wqm_wbc::{Mode, WbcController, WbcSettings};

/// The standing start and the reach command (each includer reads the fields it needs).
#[allow(dead_code)]
pub struct Standing {
    /// Configuration of the stand pose.
    pub q0: DVector<f64>,
    /// World pose of the EE in the stand pose.
    pub ee: SE3,
    /// The EE target 5 cm away, in the manipulation phase.
    pub reach: EeCommand,
}

/// The stand pose of `robot` and its reach command.
pub fn standing(robot: &Robot) -> Standing {
    let q0 = robot.pose_q("stand").expect("stand pose");
    let mut data = wqm_models::Data::new(&robot.model);
    wqm_models::forward_kinematics(&robot.model, &mut data, &q0).expect("fk");
    wqm_models::update_frame_placements(&robot.model, &mut data);
    let ee = data.o_m_f[robot.ids.ee_frame];
    let reach = EeCommand { world_from_target: SE3::new(ee.rotation, ee.translation + Vector3::new(0.05, 0.02, -0.03)), eps_ref: 0.1 };
    Standing { q0, ee, reach }
}

/// The state of tick `k`: the trunk sways in x velocity, pitch rate and height.
pub fn sway(k: u64, q0: &DVector<f64>, q: &mut DVector<f64>, v: &mut DVector<f64>) {
    let phase = (k % 200) as f64 / 200.0 * std::f64::consts::TAU;
    v[0] = 0.02 * phase.sin();
    v[4] = 0.05 * phase.cos();
    q[2] = q0[2] + 0.002 * phase.sin();
}

/// A controller of `mode` with settings `s`, reset at `q0` at rest on four wheel contacts, and
/// that state (`q`, `v`) to sway. Its time limit is raised so that outcomes never depend on
/// the machine's load (iterations bound the solve).
pub fn started(robot: &Robot, mode: Mode, mut s: WbcSettings, q0: &DVector<f64>) -> (WbcController, DVector<f64>, DVector<f64>) {
    s.solver.time_limit_s = 1.0;
    let mut ctrl = WbcController::new(robot, mode, s).expect("controller");
    let q = q0.clone();
    let v = DVector::zeros(robot.model.nv());
    ctrl.reset(&Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] });
    (ctrl, q, v)
}
