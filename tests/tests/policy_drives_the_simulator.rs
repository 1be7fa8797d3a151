//! End to end: an ONNX student behind the shared `Controller` interface drives the simulated
//! robot, the comparison's loop in miniature (measure -> control -> step).

use nalgebra::{Matrix3, Vector3};
use wqm_models::{ControlStatus, Controller, EeCommand, Measurement, Robot, SE3};
use wqm_policy::{Contract, Network, PolicyController};
use wqm_sim::{Sim, SimSettings, Terrain};

/// Runs `ctrl` for `seconds`, returning the statuses seen and the largest |tau| / limit.
fn run(ctrl: &mut dyn Controller, robot: &Robot, seconds: f64) -> (Vec<ControlStatus>, f64) {
    let mut sim = Sim::new(robot, SimSettings::default(), Terrain::Flat).unwrap();
    let (mut q, mut v) = sim.state();
    let command = EeCommand { world_from_target: SE3::new(Matrix3::identity(), Vector3::new(0.8, 0.0, 0.9)), eps_ref: 0.5 };
    let mut tau = vec![0.0; robot.model.joints().len()];
    let mut statuses = Vec::new();
    let mut worst: f64 = 0.0;
    let contact = [true; 4];
    {
        let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
        ctrl.reset(&m);
    }
    for _ in 0..(seconds / sim.settings().dt_s) as usize {
        sim.state_into(&mut q, &mut v);
        let (contact, _) = sim.wheel_contacts();
        let m = Measurement { t_s: sim.time_s(), q: &q, v: &v, wheel_contact: &contact };
        statuses.push(ctrl.control(&m, &command, &mut tau));
        for (t, j) in tau.iter().zip(robot.model.joints()) {
            assert!(t.is_finite());
            worst = worst.max(t.abs() / j.limits.effort);
        }
        sim.step(&tau).unwrap();
    }
    (statuses, worst)
}

#[test]
fn an_onnx_student_drives_the_simulated_robot_through_the_controller_interface() {
    let robot = Robot::wqm().unwrap();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../policy/tests/fixtures");
    let net = Network::load(format!("{dir}/seed_student.onnx")).unwrap();
    let mut ctrl = PolicyController::new("student", &robot, Contract::seed_default(&robot).unwrap(), net, None).unwrap();
    let (statuses, worst) = run(&mut ctrl, &robot, 1.0);
    assert_eq!(statuses.len(), 500);
    assert!(statuses.iter().all(|s| *s == ControlStatus::Ok));
    assert!(worst <= 1.0 + 1e-12, "a torque exceeded its limit: {worst}");
}

#[test]
fn a_faulty_network_never_reaches_the_actuators_as_nan() {
    let robot = Robot::wqm().unwrap();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../policy/tests/fixtures");
    let net = Network::load(format!("{dir}/nan_actor.onnx")).unwrap();
    let mut ctrl = PolicyController::new("faulty", &robot, Contract::seed_default(&robot).unwrap(), net, None).unwrap();
    let (statuses, worst) = run(&mut ctrl, &robot, 0.5);
    assert!(statuses.iter().all(|s| matches!(s, ControlStatus::Fallback(_))));
    assert!(worst <= 1.0 + 1e-12);
}
