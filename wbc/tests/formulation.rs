//! Claims about one tick of the whole-body QPs, checked against references we did not write:
//! finite differences for every task and contact Jacobian, inverse dynamics (RNEA) for the
//! equations of motion, and the constraint sets themselves.

use nalgebra::{DVector, Vector3};
use wqm_models::{
    forward_kinematics, integrate, rnea, spatial::log3, update_frame_placements, ControlStatus, Controller, Data, EeCommand,
    Measurement, Robot, SE3,
};
use wqm_wbc::kinematics::TickData;
use wqm_wbc::formulation::RowGroup;
use wqm_wbc::{HierarchyTurns, Mode, SolverOutcome, TaskKind, WbcController, WbcSettings};

/// A standing configuration with some joint motion and a deterministic pseudo-random velocity.
fn state(robot: &Robot) -> (DVector<f64>, DVector<f64>) {
    let mut q = robot.pose_q("stand").unwrap();
    let nv = robot.model.nv();
    let mut v = DVector::zeros(nv);
    let mut x = 0.37_f64;
    for k in 0..nv {
        x = (x * 3.9 + 0.11).fract();
        v[k] = 0.4 * (x - 0.5);
    }
    // Tilt a leg and bend the arm a little so that no Jacobian is trivially aligned.
    q[robot.model.joint("LF_HAA").unwrap().idx_q] = 0.1;
    q[robot.model.joint("arm_j1").unwrap().idx_q] = 0.3;
    q[robot.model.joint("arm_j4").unwrap().idx_q] = -0.4;
    (q, v)
}

fn placements(robot: &Robot, q: &DVector<f64>) -> Data {
    let mut data = Data::new(&robot.model);
    forward_kinematics(&robot.model, &mut data, q).unwrap();
    update_frame_placements(&robot.model, &mut data);
    data
}

/// The tick data at `state` and the placements at q and after integrating v for h.
fn tick_and_step() -> (Robot, TickData, DVector<f64>, Data, Data, f64) {
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    let mut tick = TickData::new(&robot).unwrap();
    tick.update(&robot, &q, &v, &[true; 4]).unwrap();
    let h = 1e-6;
    let mut q1 = q.clone();
    integrate(&robot.model, &q, &v, h, &mut q1).unwrap();
    let d0 = placements(&robot, &q);
    let d1 = placements(&robot, &q1);
    (robot, tick, v, d0, d1, h)
}

/// Twist (world-aligned) between placements h apart: (dp / h, log3(R1 R0') / h).
fn fd_twist(a: &SE3, b: &SE3, h: f64) -> (Vector3<f64>, Vector3<f64>) {
    ((b.translation - a.translation) / h, log3(&(b.rotation * a.rotation.transpose())) / h)
}

#[test]
fn ee_base_and_wheel_centre_jacobians_match_finite_differences() {
    let (_robot, tick, v, d0, d1, h) = tick_and_step();
    let frames: Vec<&wqm_wbc::kinematics::FrameKin> =
        [&tick.ee, &tick.base].into_iter().chain(tick.wheel_centers.iter()).collect();
    for fk in frames {
        let jv = &fk.jacobian * &v;
        let (lin, ang) = fd_twist(&d0.o_m_f[fk.frame], &d1.o_m_f[fk.frame], h);
        assert!((jv.fixed_rows::<3>(0) - lin).norm() < 1e-5, "frame {}: {jv} vs {lin}", fk.frame);
        assert!((jv.fixed_rows::<3>(3) - ang).norm() < 1e-5, "frame {}", fk.frame);
        // The twist the tasks damp is J v.
        assert!((fk.twist - jv).norm() < 1e-12);
    }
}

#[test]
fn the_rolling_contact_jacobian_is_the_velocity_of_the_rim_point_under_the_axle() {
    let (robot, tick, v, d0, d1, h) = tick_and_step();
    for (i, c) in tick.contacts.iter().enumerate() {
        // The material point of the wheel at the contact, followed for h.
        let wheel0 = d0.o_m_f[c.wheel.frame];
        let local = wheel0.inverse().act_point(&c.point);
        let moved = d1.o_m_f[c.wheel.frame].act_point(&local);
        let fd = (moved - c.point) / h;
        let jv = &c.jacobian * &v;
        assert!((jv - fd).norm() < 1e-5, "{jv} vs {fd}");
        assert!((c.velocity - jv).norm() < 1e-12);
        // The contact point lies one wheel radius from the axle, in the wheel plane.
        let centre = wheel0.translation;
        assert!(((c.point - centre).norm() - robot.spec.wheel_radius_m).abs() < 1e-12);
        let axis = wheel0.rotation * robot.model.joints()[robot.ids.wheel[i]].axis;
        assert!((c.point - centre).dot(&axis).abs() < 1e-12);
    }
}

#[test]
fn the_wheel_spin_column_carries_the_longitudinal_motion() {
    // Spinning a wheel alone moves its rim point under the axle along the ground, not up.
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let mut tick = TickData::new(&robot).unwrap();
    tick.update(&robot, &q, &v, &[true; 4]).unwrap();
    for (i, c) in tick.contacts.iter().enumerate() {
        let col = robot.model.joints()[robot.ids.wheel[i]].idx_v;
        let spin = c.jacobian.column(col);
        assert!((spin.norm() - robot.spec.wheel_radius_m).abs() < 1e-12);
        assert!(spin.z.abs() < 1e-12 && spin.y.abs() < 1e-9, "{spin}");
    }
}

/// Default settings without the solver's 20 ms wall-time limit (1 s instead), for tests that
/// assert a solved tick: a debug build on a loaded machine can pass 20 ms.
fn untimed() -> WbcSettings {
    let mut s = WbcSettings::default();
    s.solver.time_limit_s = 1.0;
    s
}

/// One tick at `state` toward a target 7 cm from the EE: the controller, torques and status.
/// The solver's wall-time limit is lifted to 1 s, so that the outcome never depends on how
/// loaded the machine is (the iteration limit still bounds every solve).
fn any_tick(mode: Mode, mut settings: WbcSettings, eps_ref: f64) -> (WbcController, Vec<f64>, ControlStatus) {
    settings.solver.time_limit_s = 1.0;
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    let mut ctrl = WbcController::new(&robot, mode, settings).unwrap();
    let contact = [true; 4];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let ee = placements(&robot, &q).o_m_f[robot.ids.ee_frame];
    let target = SE3::new(ee.rotation, ee.translation + Vector3::new(0.05, -0.03, 0.04));
    let mut tau = vec![0.0; 22];
    let status = ctrl.control(&m, &EeCommand { world_from_target: target, eps_ref }, &mut tau);
    (ctrl, tau, status)
}

/// [`any_tick`] that must succeed, with the robot and the state.
fn solved_tick(mode: Mode, settings: WbcSettings, eps_ref: f64) -> (Robot, WbcController, Vec<f64>, DVector<f64>, DVector<f64>) {
    let (ctrl, tau, status) = any_tick(mode, settings, eps_ref);
    assert_eq!(status, ControlStatus::Ok, "{:?}", ctrl.status());
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    (robot, ctrl, tau, q, v)
}

/// Largest violation of the equations of motion by a tick's solution and torques, against
/// RNEA: `rnea(q, v, vdot) = S' tau + sum J_c' f`.
fn eom_residual(robot: &Robot, ctrl: &WbcController, tau: &[f64], q: &DVector<f64>, v: &DVector<f64>) -> f64 {
    let x = ctrl.solution();
    let vdot = x.rows(0, robot.model.nv()).into_owned();
    let mut data = Data::new(&robot.model);
    let id = rnea(&robot.model, &mut data, q, v, &vdot).unwrap().clone();
    let mut generalized = DVector::zeros(robot.model.nv());
    for (i, c) in ctrl.tick_data().contacts.iter().enumerate() {
        generalized += c.jacobian.transpose() * x.fixed_rows::<3>(ctrl.layout().force(i).start);
    }
    for (k, j) in robot.model.joints().iter().enumerate() {
        generalized[j.idx_v] += tau[k];
    }
    (&id - &generalized).amax()
}

fn check_physics(mode: Mode, direct_first: bool) {
    let mut settings = WbcSettings::default();
    settings.solver.direct_first = direct_first;
    let (robot, ctrl, tau, q, v) = solved_tick(mode, settings.clone(), 0.2);
    // This tick binds no inequality: with `direct_first` every QP is solved directly.
    let st = ctrl.status();
    assert_eq!(st.direct_qps, if direct_first { st.qps } else { 0 }, "{st:?}");
    let layout = *ctrl.layout();
    let x = ctrl.solution();
    let vdot = x.rows(0, robot.model.nv()).into_owned();
    let tick = ctrl.tick_data();
    for (i, c) in tick.contacts.iter().enumerate() {
        let f = x.fixed_rows::<3>(layout.force(i).start).into_owned();
        // Friction cone and normal-force bounds.
        let mu = settings.contact.friction;
        assert!(f.xy().norm() <= mu * f.z + 1e-6, "contact {i}: {f}");
        assert!(f.z >= settings.contact.normal_force_min_n - 1e-6 && f.z <= settings.contact.normal_force_max_n + 1e-6);
        // Rolling without slip at acceleration level.
        let a_c = &c.jacobian * &vdot + c.bias + settings.contact.slip_velocity_gain * c.velocity;
        assert!(a_c.norm() < 1e-6, "{mode:?}: contact {i} accelerates: {a_c}");
    }
    for (k, j) in robot.model.joints().iter().enumerate() {
        assert!(tau[k].abs() <= settings.torque.limit_fraction * j.limits.effort + 1e-6, "{}: {}", j.name, tau[k]);
    }
    let residual = eom_residual(&robot, &ctrl, &tau, &q, &v);
    assert!(residual < 1e-6, "{mode:?}: equations of motion violated by {residual}");
}

#[test]
fn a_wqp_solution_satisfies_the_equations_of_motion_rolling_cones_and_torque_limits() {
    check_physics(Mode::Weighted, true);
    check_physics(Mode::Weighted, false);
}

#[test]
fn an_hqp_solution_satisfies_the_equations_of_motion_rolling_cones_and_torque_limits() {
    check_physics(Mode::Hierarchical, true);
    check_physics(Mode::Hierarchical, false);
}

/// The same tick with and without `solver.direct_first`: the solutions and torques.
fn direct_and_clarabel(mode: Mode, mut s: WbcSettings, eps_ref: f64) -> (WbcController, Vec<f64>, WbcController, Vec<f64>) {
    s.solver.direct_first = true;
    let (_, direct, tau_direct, ..) = solved_tick(mode, s.clone(), eps_ref);
    s.solver.direct_first = false;
    let (_, clarabel, tau_clarabel, ..) = solved_tick(mode, s, eps_ref);
    (direct, tau_direct, clarabel, tau_clarabel)
}

#[test]
fn the_direct_solve_is_the_optimum_clarabel_finds_when_no_inequality_binds() {
    // The weighted QP is the same problem: equal to Clarabel's tolerance. In the hierarchy the
    // direct solve holds the levels above exactly where Clarabel keeps them in a band of 1e-4
    // relative, so the lower levels may differ by about that much.
    // Where an inequality binds (measured: eps_ref 1.3 here, a joint limit) Clarabel solves
    // some QPs in both runs, and the solutions agree all the same.
    for (mode, tol) in [(Mode::Weighted, 1e-6), (Mode::Hierarchical, 1e-3)] {
        let mut all_direct = 0;
        for eps_ref in [0.2, 1.3, 3.0] {
            let (direct, tau_d, clarabel, tau_c) = direct_and_clarabel(mode, WbcSettings::default(), eps_ref);
            let st = direct.status();
            eprintln!("{mode:?} eps_ref {eps_ref}: {} of {} QPs direct", st.direct_qps, st.qps);
            all_direct += usize::from(st.direct_qps == st.qps && st.iterations == 0);
            assert_eq!(clarabel.status().direct_qps, 0);
            let (xd, xc) = (direct.solution(), clarabel.solution());
            let err = (xd - xc).amax();
            assert!(err <= tol * (1.0 + xc.amax()), "{mode:?} eps_ref {eps_ref}: solutions differ by {err} (|x| {})", xc.amax());
            for (k, (a, b)) in tau_d.iter().zip(&tau_c).enumerate() {
                assert!((a - b).abs() <= tol * (1.0 + b.abs()) * 10.0, "{mode:?} eps_ref {eps_ref}: joint {k} torque {a} against {b}");
            }
        }
        assert!(all_direct >= 2, "{mode:?}: {all_direct} of 3 ticks solved directly throughout");
    }
}

/// Default settings with a trunk posture task asking for far more angular acceleration than
/// the torques give.
fn overdemanding_trunk() -> WbcSettings {
    let mut s = WbcSettings::default();
    s.trunk.kp_rot = 1e6;
    s.trunk.kd_rot = 1e5;
    s
}

#[test]
fn a_binding_inequality_sends_the_qp_to_clarabel() {
    // The trunk asks for more angular acceleration than the torque limits give: the
    // equality-constrained optimum breaks a torque limit, so the direct solve is declined and
    // Clarabel's solution (with the limit active) is the tick's, as with `direct_first` off.
    let mut s = overdemanding_trunk();
    s.hqp.speculative_first_level = false;
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let (direct, tau_d, clarabel, tau_c) = direct_and_clarabel(mode, s.clone(), 1.3);
        let st = direct.status();
        assert!(st.direct_qps < st.qps && st.iterations > 0, "{mode:?}: {st:?}");
        // The status names the constraint the direct solution broke most in the tick's last
        // declined QP: an inequality (measured: a friction cone, in the weighted QP and in the
        // hierarchy's last level; the torque limits are broken too).
        let declined = st.direct_declined.expect("a declined direct solve");
        let inequality = [RowGroup::NormalForce, RowGroup::Pyramid, RowGroup::TorqueLimit, RowGroup::JointLimit, RowGroup::FrictionCone];
        assert!(matches!(declined.row, Some((g, _)) if inequality.contains(&g)), "{mode:?}: {declined:?}");
        let at_limit = Robot::wqm().unwrap().model.joints().iter().zip(&tau_c).any(|(j, t)| t.abs() > 0.999 * s.torque.limit_fraction * j.limits.effort);
        assert!(at_limit, "{mode:?}: no torque at its limit: {tau_c:?}");
        // The first level (or the weighted QP) is Clarabel's in both runs: its optimum is the
        // same (in the hierarchy to the band the levels below may use).
        let (rd, rc) = (direct.status().residual(TaskKind::TrunkPosture), clarabel.status().residual(TaskKind::TrunkPosture));
        let tol = if mode == Mode::Weighted { 1e-6 } else { 1e-4 };
        assert!((rd - rc).abs() <= tol * (1.0 + rc), "{mode:?}: trunk residual {rd} against {rc}");
        // The weighted QP is one problem, solved by Clarabel in both runs: a declined direct
        // solve leaves Clarabel's problem as it was, so the solution is the same. (In the hierarchy the levels below
        // hold this first level's rows exactly where Clarabel keeps them in a band of 1e-4
        // relative, which for trunk targets of 1e5 is wide: the levels below differ.)
        if mode == Mode::Weighted {
            let (xd, xc) = (direct.solution(), clarabel.solution());
            assert!((xd - xc).amax() <= 1e-6 * (1.0 + xc.amax()), "{mode:?}: {}", (xd - xc).amax());
            for (k, (a, b)) in tau_d.iter().zip(&tau_c).enumerate() {
                assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{mode:?}: joint {k} torque {a} against {b}");
            }
        }
    }
}

#[test]
fn the_com_task_rows_are_the_centre_of_mass_acceleration_from_finite_differences() {
    // The rows say `(1/m) sum f_xy = c''_xy` (Newton for the whole robot, which the base rows of
    // the equations of motion impose). Check it on a solved tick: c'' by central differences
    // of the CoM velocity `J_com(q(t)) v(t)` along the solution, against the rows' value.
    let (robot, ctrl, _, q, v) = solved_tick(Mode::Weighted, WbcSettings::default(), 0.2);
    let model = &robot.model;
    let x = ctrl.solution();
    let vdot = x.rows(0, model.nv()).into_owned();
    let mut data = Data::new(model);
    let h = 1e-5;
    let mut com_velocity = |dt: f64| {
        let mut qh = q.clone();
        integrate(model, &q, &v, dt, &mut qh).unwrap();
        let vh = &v + &vdot * dt;
        wqm_models::jacobian_center_of_mass(model, &mut data, &qh).unwrap() * vh
    };
    let fd = (com_velocity(h) - com_velocity(-h)) / (2.0 * h);
    let rows = ctrl.task_rows();
    let r = rows.range[TaskKind::Com as usize].clone();
    assert_eq!(r.len(), 2);
    let value = rows.a.rows(r.start, 2) * x;
    for axis in 0..2 {
        assert!((value[axis] - fd[axis]).abs() < 1e-4 * (1.0 + fd.norm()), "axis {axis}: rows {} against {}", value[axis], fd[axis]);
    }
    // The vertical part follows the same law: sum f_z / m - g.
    let fz: f64 = (0..ctrl.layout().n_contacts()).map(|i| x[ctrl.layout().force(i).start + 2]).sum();
    let az = fz / model.total_mass() + model.gravity.z;
    assert!((az - fd.z).abs() < 1e-4 * (1.0 + fd.norm()), "vertical {az} against {}", fd.z);
    // And the task acts: it has a nonzero target on this tick (the arm out of its stand pose).
    assert!(rows.b.rows(r.start, 2).norm() > 0.0);
}

/// One tick with a target 3 m behind whose gripper points backward: the plan turns half a
/// revolution (the wheels slide where the controller skid-steers).
fn half_turn_tick(mode: Mode, mut settings: WbcSettings) -> (Robot, WbcController, Vec<f64>, DVector<f64>, DVector<f64>) {
    settings.solver.time_limit_s = 1.0;
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    let mut ctrl = WbcController::new(&robot, mode, settings).unwrap();
    let contact = [true; 4];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let ee = placements(&robot, &q).o_m_f[robot.ids.ee_frame];
    let back = wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, std::f64::consts::PI)) * ee.rotation;
    let target = SE3::new(back, ee.translation + Vector3::new(-3.0, 0.0, 0.0));
    let mut tau = vec![0.0; 22];
    let status = ctrl.control(&m, &EeCommand { world_from_target: target, eps_ref: 6.5 }, &mut tau);
    assert_eq!(status, ControlStatus::Ok, "{:?}", ctrl.status());
    (robot, ctrl, tau, q, v)
}

fn check_sliding_physics(mode: Mode, turns: HierarchyTurns) {
    let mut s = WbcSettings::default();
    s.skid.hierarchical = true;
    s.skid.hierarchy_turns = turns;
    // The test state's slips (0.13 m/s and more) are below the default blending speed (0.3):
    // lower it, so that the friction is the measured slip's alone. The state's base velocity
    // (up to 0.2 m/s per axis) would make the translation hold's common rim speed outweigh
    // the turn's spin against each other, which this test checks: hold off (the hold has its
    // own test in `skid.rs`).
    s.skid.min_slip_speed_mps = 0.05;
    s.skid.translation_gain = 0.0;
    let (robot, ctrl, tau, q, v) = half_turn_tick(mode, s.clone());
    assert!(ctrl.status().skidding, "{mode:?}: a turn of half a revolution must slide the wheels");
    let layout = *ctrl.layout();
    let x = ctrl.solution();
    let vdot = x.rows(0, robot.model.nv()).into_owned();
    let tick = ctrl.tick_data();
    let skid = ctrl.skid();
    let mut spins = Vec::new();
    for (i, c) in tick.contacts.iter().enumerate() {
        let f = x.fixed_rows::<3>(layout.force(i).start).into_owned();
        // Coulomb friction of the sliding-friction coefficient, against the measured slip
        // (the test state's slip is faster than the blending speed everywhere).
        let slip = c.velocity.xy();
        assert!(slip.norm() > s.skid.min_slip_speed_mps, "contact {i}: slip {slip}");
        let expected = -s.skid.sliding_friction * f.z * slip.normalize();
        assert!((f.xy() - expected).norm() < 1e-6 * f.z.max(1.0), "{mode:?}: contact {i}: {f} vs {expected}");
        assert!((skid.friction_per_normal[i].norm() - s.skid.sliding_friction).abs() < 1e-12);
        // (The levels below the first of the hierarchy keep the bounds widened by 1e-4 of
        // their size per level.)
        assert!(f.z >= s.contact.normal_force_min_n * (1.0 - 1e-3) - 1e-3, "{mode:?}: contact {i}: {f}");
        // The normal direction still rolls; the tangential ones are free.
        let a_c = &c.jacobian * &vdot + c.bias + s.contact.slip_velocity_gain * c.velocity;
        assert!(a_c.z.abs() < 1e-6, "{mode:?}: contact {i} leaves the ground: {a_c}");
        spins.push(skid.wheel_speed_ref[i]);
    }
    // A turn to the left or right: the two sides spin against each other.
    let y: Vec<f64> = tick.contacts.iter().map(|c| c.point.y - tick.base.world_from_frame.translation.y).collect();
    for i in 0..4 {
        for j in 0..4 {
            if y[i] * y[j] < 0.0 {
                assert!(spins[i] * spins[j] < 0.0, "wheels {i} and {j} on opposite sides spin the same way: {spins:?}");
            }
        }
    }
    for (k, j) in robot.model.joints().iter().enumerate() {
        let bound = s.torque.limit_fraction * j.limits.effort;
        assert!(tau[k].abs() <= bound * (1.0 + 1e-3) + 1e-3, "{}: {}", j.name, tau[k]);
    }
    let residual = eom_residual(&robot, &ctrl, &tau, &q, &v);
    assert!(residual < 1e-6, "{mode:?}: equations of motion violated by {residual}");
}

#[test]
fn a_sliding_wqp_tick_carries_coulomb_friction_and_satisfies_the_equations_of_motion() {
    check_sliding_physics(Mode::Weighted, HierarchyTurns::Weighted);
}

#[test]
fn a_sliding_hqp_tick_carries_coulomb_friction_and_satisfies_the_equations_of_motion() {
    check_sliding_physics(Mode::Hierarchical, HierarchyTurns::Weighted);
    check_sliding_physics(Mode::Hierarchical, HierarchyTurns::Levels);
}

#[test]
fn a_sliding_hierarchy_tick_is_the_weighted_controllers_tick_unless_its_levels_are_asked_for() {
    let mut s = WbcSettings::default();
    s.skid.hierarchical = true;
    let (_, wqp, tau_w, ..) = half_turn_tick(Mode::Weighted, s.clone());
    let (_, hqp, tau_h, ..) = half_turn_tick(Mode::Hierarchical, s.clone());
    assert!(wqp.status().skidding && hqp.status().skidding);
    assert_eq!(hqp.status().qps, 1, "{:?}", hqp.status());
    let (xw, xh) = (wqp.solution(), hqp.solution());
    assert!((xw - xh).norm() <= 1e-9 * (1.0 + xw.norm()), "solutions differ by {}", (xw - xh).norm());
    for (a, b) in tau_w.iter().zip(&tau_h) {
        assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "torques {a} and {b}");
    }
    // With its levels the hierarchy solves more than one QP, to another optimum.
    s.skid.hierarchy_turns = HierarchyTurns::Levels;
    let (_, levels, ..) = half_turn_tick(Mode::Hierarchical, s);
    assert!(levels.status().skidding && levels.status().qps >= 2, "{:?}", levels.status());
    assert!((levels.solution() - xw).norm() > 1e-6 * (1.0 + xw.norm()));
    // Once the wheels roll, the hierarchy is strict again (the standing tick: several QPs).
    let mut s = WbcSettings::default();
    s.skid.hierarchical = true;
    let (_, rolling, ..) = solved_tick(Mode::Hierarchical, s, 0.2);
    assert!(!rolling.status().skidding && rolling.status().qps >= 2, "{:?}", rolling.status());
}

#[test]
fn by_default_the_hierarchy_skid_steers_and_without_skid_hierarchical_it_turns_on_rolling_contacts() {
    let (.., ctrl, _, _, _) = half_turn_tick(Mode::Hierarchical, WbcSettings::default());
    assert!(ctrl.status().skidding);
    let mut s = WbcSettings::default();
    s.skid.hierarchical = false;
    let (.., ctrl, _, _, _) = half_turn_tick(Mode::Hierarchical, s);
    assert!(!ctrl.status().skidding);
}

#[test]
fn with_skid_steering_off_a_turn_keeps_rolling_contacts() {
    let mut s = WbcSettings::default();
    s.skid.enabled = false;
    let (robot, ctrl, ..) = half_turn_tick(Mode::Weighted, s.clone());
    assert!(!ctrl.status().skidding);
    let vdot = ctrl.solution().rows(0, robot.model.nv()).into_owned();
    for c in &ctrl.tick_data().contacts {
        let a_c = &c.jacobian * &vdot + c.bias + s.contact.slip_velocity_gain * c.velocity;
        assert!(a_c.norm() < 1e-6, "a rolling contact accelerates: {a_c}");
    }
}

#[test]
fn the_pyramid_option_keeps_forces_inside_the_inscribed_pyramid() {
    let mut s = WbcSettings::default();
    s.contact.cone = wqm_wbc::ConeKind::Pyramid;
    let (_, ctrl, ..) = solved_tick(Mode::Weighted, s.clone(), 0.2);
    let layout = *ctrl.layout();
    for i in 0..4 {
        let f = ctrl.solution().fixed_rows::<3>(layout.force(i).start).into_owned();
        let bound = s.contact.friction / std::f64::consts::SQRT_2 * f.z + 1e-6;
        assert!(f.x.abs() <= bound && f.y.abs() <= bound, "{f}");
    }
}

fn hierarchy(levels: &[&[&str]]) -> WbcSettings {
    let mut s = WbcSettings::default();
    s.hqp.levels = levels.iter().map(|l| l.iter().map(|n| n.to_string()).collect()).collect();
    s
}

/// The weighted objective of the tasks `kinds` at the controller's solution.
fn objective(ctrl: &WbcController, kinds: &[TaskKind]) -> f64 {
    let rows = ctrl.task_rows();
    let s = ctrl.settings();
    let x = ctrl.solution();
    let phase = ctrl.status().phase_d;
    let a = s.hqp.activation_min;
    kinds
        .iter()
        .map(|&k| {
            let scale = match k {
                TaskKind::EePose => ((1.0 - phase - a) / (1.0 - a)).max(0.0),
                TaskKind::ArmStow => ((phase - a) / (1.0 - a)).max(0.0),
                _ => 1.0,
            };
            let r = rows.range[k as usize].clone();
            let res = rows.a.rows(r.start, r.len()) * x - rows.b.rows(r.start, r.len());
            k.weight(s) * scale * res.norm_squared()
        })
        .sum()
}

/// The norm of the band that `levels` levels below keep a task's rows in: relative 1e-4 of
/// each row's target per level (`CARRY_MARGIN` in the formulation).
fn band(ctrl: &WbcController, kind: TaskKind, levels: usize) -> f64 {
    let rows = ctrl.task_rows();
    let r = rows.range[kind as usize].clone();
    rows.b.rows(r.start, r.len()).iter().map(|b| (levels as f64 * 1e-4 * (1.0 + b.abs())).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn in_the_hqp_a_conflicting_lower_level_never_changes_the_optimum_of_the_levels_above() {
    // eps_ref where D = 1/2: the EE task and the arm stow task are both active, and they
    // conflict (the stow pose puts the EE elsewhere).
    let top: &[&str] = &["trunk_posture"];
    let second: &[&str] = &["ee_pose", "drive", "wheel_placement"];
    let eps = 1.3;
    let (_, base, ..) = solved_tick(Mode::Hierarchical, hierarchy(&[top, second]), eps);
    let (_, more, ..) = solved_tick(Mode::Hierarchical, hierarchy(&[top, second, &["arm_stow"], &["posture", "torque"]]), eps);
    let level2 = [TaskKind::EePose, TaskKind::Drive, TaskKind::WheelPlacement];
    let o_base = objective(&base, &level2);
    let o_more = objective(&more, &level2);
    let t_base = base.status().residual(TaskKind::TrunkPosture);
    let t_more = more.status().residual(TaskKind::TrunkPosture);
    // Up to the band each level below keeps the rows above in (relative 1e-4 per level).
    let allowed = band(&more, TaskKind::TrunkPosture, 3);
    assert!((t_more - t_base).abs() <= allowed, "trunk level changed: {t_base} -> {t_more} (band {allowed})");
    assert!((o_more - o_base).abs() <= 1e-3 * (1.0 + o_base), "second level changed: {o_base} -> {o_more}");
    // The lower level did act: the stow residual went down.
    let s_base = base.status().residual(TaskKind::ArmStow);
    let s_more = more.status().residual(TaskKind::ArmStow);
    assert!(s_more < s_base, "stow residual {s_base} -> {s_more}");
    // Whereas in the weighted QP the same conflicting task does move the EE optimum.
    let mut without = WbcSettings::default();
    without.arm_stow.weight = 0.0;
    let (_, w0, ..) = solved_tick(Mode::Weighted, without, eps);
    let (_, w1, ..) = solved_tick(Mode::Weighted, WbcSettings::default(), eps);
    let e0 = w0.status().residual(TaskKind::EePose);
    let e1 = w1.status().residual(TaskKind::EePose);
    assert!(e1 > e0 + 1e-2, "weighted: the stow task should trade against the EE: {e0} -> {e1}");
}

fn fallback_is_safe(mode: Mode, q: &DVector<f64>, v: &DVector<f64>, settings: WbcSettings) -> ControlStatus {
    let robot = Robot::wqm().unwrap();
    let mut ctrl = WbcController::new(&robot, mode, settings).unwrap();
    let contact = [true; 4];
    let (q0, v0) = state(&robot);
    let m0 = Measurement { t_s: 0.0, q: &q0, v: &v0, wheel_contact: &contact };
    ctrl.reset(&m0);
    let target = placements(&robot, &q0).o_m_f[robot.ids.ee_frame];
    let command = EeCommand { world_from_target: target, eps_ref: 0.0 };
    let mut tau = vec![0.0; 22];
    let mut last = ControlStatus::Ok;
    for k in 0..3 {
        let m = Measurement { t_s: 0.002 * k as f64, q, v, wheel_contact: &contact };
        last = ctrl.control(&m, &command, &mut tau);
        for (t, j) in tau.iter().zip(robot.model.joints()) {
            assert!(t.is_finite() && t.abs() <= j.limits.effort, "{}: {t}", j.name);
        }
        assert_eq!(ctrl.status().fallback.is_some(), matches!(last, ControlStatus::Fallback(_)));
    }
    last
}

#[test]
fn a_non_finite_state_gives_the_fallback_with_finite_torques_in_limits() {
    let robot = Robot::wqm().unwrap();
    let (mut q, mut v) = state(&robot);
    q[9] = f64::NAN;
    v[3] = f64::INFINITY;
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let status = fallback_is_safe(mode, &q, &v, WbcSettings::default());
        assert!(matches!(&status, ControlStatus::Fallback(why) if why.contains("non-finite")), "{status:?}");
    }
}

#[test]
fn a_state_of_the_wrong_length_gives_the_fallback_naming_the_lengths() {
    let robot = Robot::wqm().unwrap();
    let (q, _) = state(&robot);
    let v = DVector::zeros(27);
    let status = fallback_is_safe(Mode::Weighted, &q, &v, WbcSettings::default());
    assert!(matches!(&status, ControlStatus::Fallback(why) if why.contains("v 27 (expected 28)")), "{status:?}");
}

#[test]
fn a_solver_that_stops_early_gives_the_fallback_and_says_so() {
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    let mut s = WbcSettings::default();
    s.solver.max_iter = 1;
    // Clarabel's path: the direct solve meets this tick without it.
    s.solver.direct_first = false;
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let status = fallback_is_safe(mode, &q, &v, s.clone());
        assert!(matches!(&status, ControlStatus::Fallback(why) if why.contains("MaxIterations")), "{mode:?}: {status:?}");
    }
}

#[test]
fn a_failed_lower_level_keeps_the_optimum_of_the_levels_above() {
    // eps_ref where D = 1/2, so that all four levels solve. An iteration limit that fails one
    // level between the first and the last and no other (searched upward from the limits at
    // which the first level fails; measured: 12, the stow level).
    let eps = 1.3;
    let mut defaults = WbcSettings::default();
    defaults.hqp.keep_levels_above = true;
    // The search below was calibrated on this problem with the wheel placement weight it had
    // then; with the default 10 the hierarchy is AlmostSolved at the limit 12.
    defaults.wheel_placement.weight = 5.0;
    // Clarabel's path: the direct solve meets every level of this tick without it.
    defaults.solver.direct_first = false;
    let last_level = defaults.hqp.levels.len() - 1;
    let mut found = None;
    for max_iter in 2..=50 {
        let mut s = defaults.clone();
        s.solver.max_iter = max_iter;
        let (ctrl, tau, status) = any_tick(Mode::Hierarchical, s, eps);
        let outcome = ctrl.status().outcome;
        let why = ctrl.status().truncated.clone().unwrap_or_default();
        let one_middle = (1..last_level).any(|l| why == format!("QP {l}: MaxIterations"));
        if outcome == SolverOutcome::Truncated && one_middle {
            found = Some((max_iter, ctrl, tau, status));
            break;
        }
        assert!(matches!(outcome, SolverOutcome::Failed | SolverOutcome::Truncated), "max_iter {max_iter}: {outcome:?} before a single middle level failed");
    }
    let (max_iter, ctrl, tau, status) = found.expect("no iteration limit truncates the hierarchy");
    assert_eq!(status, ControlStatus::Ok);
    let why = ctrl.status().truncated.clone().unwrap();
    eprintln!("max_iter {max_iter}: truncated, {why}; {} QPs", ctrl.status().qps);
    assert!(why.contains("MaxIterations"), "{why}");
    let level: usize = why.strip_prefix("QP ").and_then(|r| r.split(':').next()).and_then(|n| n.parse().ok()).unwrap();
    assert!(level >= 1, "{why}");
    // The levels above the failed one are at the optimum of the hierarchy made of them alone.
    let mut above = defaults.clone();
    above.solver.max_iter = max_iter;
    above.hqp.levels.truncate(level);
    let (reference, _, status_ref) = any_tick(Mode::Hierarchical, above.clone(), eps);
    assert_eq!(status_ref, ControlStatus::Ok, "{:?}", reference.status());
    assert!(matches!(reference.status().outcome, SolverOutcome::Solved | SolverOutcome::AlmostSolved), "{:?}", reference.status());
    for names in &above.hqp.levels {
        let kinds: Vec<TaskKind> = names.iter().filter_map(|n| TaskKind::from_name(n)).collect();
        let (o, o_ref) = (objective(&ctrl, &kinds), objective(&reference, &kinds));
        assert!((o - o_ref).abs() <= 1e-3 * (1.0 + o_ref), "level {names:?}: {o_ref} alone, {o} in the truncated tick");
    }
    // The regularisation level below the failed one was solved: its objective is below that
    // of the levels above alone, whose optimum is feasible for it (measured: 120.29 against
    // 120.78; the levels above leave it two degrees of freedom).
    let last = [TaskKind::Posture, TaskKind::ContactForce, TaskKind::Torque];
    let (o, o_ref) = (objective(&ctrl, &last), objective(&reference, &last));
    assert!(o < (1.0 - 1e-3) * o_ref, "regularisation {o_ref} without the levels below, {o} in the truncated tick");
    // And they keep the physics: the equations of motion against RNEA.
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    assert!(eom_residual(&robot, &ctrl, &tau, &q, &v) < 1e-6);
    // Without `keep_levels_above` the same tick gives the fallback and names the failure.
    let mut strict = defaults;
    strict.solver.max_iter = max_iter;
    strict.hqp.keep_levels_above = false;
    let (ctrl, _, status) = any_tick(Mode::Hierarchical, strict, eps);
    assert!(matches!(&status, ControlStatus::Fallback(w) if w.contains("MaxIterations")), "{status:?}");
    assert_eq!(ctrl.status().outcome, SolverOutcome::Failed);
}

#[test]
fn skipping_the_first_level_when_its_tasks_are_met_exactly_keeps_the_optimum_of_every_level() {
    let eps = 1.3;
    let mut full = WbcSettings::default();
    full.hqp.speculative_first_level = false;
    let mut skip = full.clone();
    skip.hqp.speculative_first_level = true;
    let (robot, spec, tau, q, v) = solved_tick(Mode::Hierarchical, skip, eps);
    let (.., plain, _, _, _) = solved_tick(Mode::Hierarchical, full.clone(), eps);
    assert_eq!(spec.status().qps + 1, plain.status().qps, "{:?} {:?}", spec.status(), plain.status());
    // Every level's objective as in the full hierarchy (the first level's rows to the band).
    for names in &full.hqp.levels {
        let kinds: Vec<TaskKind> = names.iter().filter_map(|n| TaskKind::from_name(n)).collect();
        let (o, o_ref) = (objective(&spec, &kinds), objective(&plain, &kinds));
        assert!((o - o_ref).abs() <= 1e-3 * (1.0 + o_ref), "level {names:?}: {o_ref} in full, {o} skipping the first");
    }
    let allowed = band(&spec, TaskKind::TrunkPosture, 3);
    assert!(spec.status().residual(TaskKind::TrunkPosture) <= allowed, "{:?} (band {allowed})", spec.status());
    assert!(eom_residual(&robot, &spec, &tau, &q, &v) < 1e-6);
}

#[test]
fn a_first_level_that_cannot_be_met_exactly_is_solved_after_all() {
    let mut s = overdemanding_trunk();
    s.hqp.speculative_first_level = true;
    let mut full = s.clone();
    full.hqp.speculative_first_level = false;
    let (_, spec, tau, ..) = solved_tick(Mode::Hierarchical, s, 1.3);
    let (_, plain, tau_plain, ..) = solved_tick(Mode::Hierarchical, full, 1.3);
    assert!(plain.status().residual(TaskKind::TrunkPosture) > 1.0, "{:?}", plain.status());
    // The speculative solve failed and counts as a QP, not as a failure; the rest is the
    // full hierarchy (to 1e-9: the second level's solver ran once more on other data).
    assert_eq!(spec.status().qps, plain.status().qps + 1);
    assert!(matches!(spec.status().outcome, SolverOutcome::Solved | SolverOutcome::AlmostSolved));
    assert!((spec.solution() - plain.solution()).amax() <= 1e-9 * (1.0 + plain.solution().amax()));
    for (a, b) in tau.iter().zip(&tau_plain) {
        assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn an_unreachable_target_far_away_still_gives_finite_torques_in_limits() {
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let mut ctrl = WbcController::new(&robot, mode, untimed()).unwrap();
        let contact = [true; 4];
        let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
        ctrl.reset(&m);
        let far = SE3::new(nalgebra::Matrix3::identity(), Vector3::new(100.0, -50.0, 30.0));
        let mut tau = vec![0.0; 22];
        let status = ctrl.control(&m, &EeCommand { world_from_target: far, eps_ref: 0.1 }, &mut tau);
        assert_eq!(status, ControlStatus::Ok, "{mode:?}");
        assert_eq!(ctrl.status().outcome, SolverOutcome::Solved);
        for (t, j) in tau.iter().zip(robot.model.joints()) {
            assert!(t.is_finite() && t.abs() <= j.limits.effort);
        }
    }
}

#[test]
fn a_wheel_out_of_contact_carries_no_force() {
    let robot = Robot::wqm().unwrap();
    let (q, v) = state(&robot);
    let mut ctrl = WbcController::new(&robot, Mode::Weighted, untimed()).unwrap();
    let contact = [true, true, false, true];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let target = placements(&robot, &q).o_m_f[robot.ids.ee_frame];
    let mut tau = vec![0.0; 22];
    assert_eq!(ctrl.control(&m, &EeCommand { world_from_target: target, eps_ref: 0.0 }, &mut tau), ControlStatus::Ok);
    let f = ctrl.solution().fixed_rows::<3>(ctrl.layout().force(2).start).into_owned();
    assert!(f.norm() < 1e-6, "{f}");
    let others: f64 = (0..4).filter(|&i| i != 2).map(|i| ctrl.solution()[ctrl.layout().force(i).start + 2]).sum();
    assert!(others > 0.5 * robot.model.total_mass() * 9.81);
}

/// The wheel placement rows `(A, b)` of one tick at the stand pose with base velocity `v_base`
/// (body frame: linear, angular) and every joint at rest.
fn wheel_placement_rows(rotating_target: bool, v_base: [f64; 6]) -> (nalgebra::DMatrix<f64>, DVector<f64>) {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let mut v = DVector::zeros(robot.model.nv());
    v.rows_mut(0, 6).copy_from_slice(&v_base);
    let mut settings = WbcSettings::default();
    settings.solver.time_limit_s = 1.0;
    settings.wheel_placement.rotating_target = rotating_target;
    let mut ctrl = WbcController::new(&robot, Mode::Weighted, settings).unwrap();
    let contact = [true; 4];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let ee = placements(&robot, &q).o_m_f[robot.ids.ee_frame];
    let mut tau = vec![0.0; 22];
    ctrl.control(&m, &EeCommand { world_from_target: ee, eps_ref: 0.0 }, &mut tau);
    let rows = ctrl.task_rows();
    let r = rows.range[TaskKind::WheelPlacement as usize].clone();
    (rows.a.rows(r.start, r.len()).into_owned(), rows.b.rows(r.start, r.len()).into_owned())
}

#[test]
fn a_robot_turning_rigidly_with_its_wheels_at_nominal_satisfies_the_wheel_placement_task() {
    // At the stand pose the wheels are exactly at their nominal places. Turning rigidly at a
    // constant 0.5 rad/s (vdot = 0), the wheel centres stay there in the trunk's frame, so
    // the task asks for nothing: b = 0 (its residual at vdot = 0).
    let (_, b) = wheel_placement_rows(true, [0.0, 0.0, 0.0, 0.0, 0.0, 0.5]);
    assert!(b.amax() < 1e-9, "b = {b}");
    // With the target fixed in the world-aligned frame, the damping brakes the turn: about
    // kd w r = 14 x 0.5 x 0.3 m/s^2 per wheel.
    let (_, b_fixed) = wheel_placement_rows(false, [0.0, 0.0, 0.0, 0.0, 0.0, 0.5]);
    assert!(b_fixed.amax() > 1.0, "b = {b_fixed}");
}

#[test]
fn a_trunk_yaw_acceleration_carrying_the_wheels_along_is_no_wheel_placement_error() {
    // At rest, a yaw acceleration of the whole robot (base only, joints at rest) moves the
    // wheels with the trunk: A vdot = 0.
    let (a, b) = wheel_placement_rows(true, [0.0; 6]);
    assert!(b.amax() < 1e-9, "b = {b}");
    let robot = Robot::wqm().unwrap();
    let mut vdot = DVector::zeros(a.ncols());
    vdot[5] = 2.0;
    assert!((&a * &vdot).amax() < 1e-9, "A vdot = {}", &a * &vdot);
    // Without the turning target the task sees the carried wheels as moving off.
    let (a_fixed, _) = wheel_placement_rows(false, [0.0; 6]);
    assert!((&a_fixed * &vdot).amax() > 0.1, "A vdot = {}", &a_fixed * &vdot);
    // And the rows are per wheel: one hip accelerating moves only its own wheel's rows.
    let haa = robot.model.joint("LF_HAA").unwrap().idx_v;
    let mut hip = DVector::zeros(a.ncols());
    hip[haa] = 1.0;
    let moved: Vec<usize> = (0..a.nrows()).filter(|&r| (&a * &hip)[r].abs() > 1e-9).collect();
    assert!(!moved.is_empty() && moved.iter().all(|&r| r / 2 == moved[0] / 2), "rows moved: {moved:?}");
}

/// One weighted tick from the stand pose toward a target `distance` m from the base origin,
/// behind the trunk: the controller after it.
fn tick_toward_distance(settings: WbcSettings, distance: f64) -> WbcController {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let mut ctrl = WbcController::new(&robot, Mode::Weighted, settings).unwrap();
    let contact = [true; 4];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let base = placements(&robot, &q).o_m_f[robot.ids.base_frame];
    let at = base.translation + base.rotation * Vector3::new(-distance * 0.8, distance * 0.6, 0.0);
    let target = SE3::new(base.rotation, Vector3::new(at.x, at.y, 0.6));
    let mut tau = vec![0.0; 22];
    let status = ctrl.control(&m, &EeCommand { world_from_target: target, eps_ref: 0.3 }, &mut tau);
    assert_eq!(status, ControlStatus::Ok, "{:?}", ctrl.status());
    ctrl
}

#[test]
fn the_com_weight_ramps_to_its_value_beyond_reach_with_the_targets_distance_and_is_flat_by_default() {
    let mut s = untimed();
    s.com.weight = 30.0;
    s.com.weight_beyond = Some(300.0);
    s.com.beyond_distance_m = [0.8, 1.0];
    for (distance, expected) in [(0.4, 30.0), (0.8, 30.0), (0.9, 165.0), (1.0, 300.0), (1.4, 300.0)] {
        let ctrl = tick_toward_distance(s.clone(), distance);
        let w = ctrl.status().com_weight;
        assert!((w - expected).abs() < 1e-9, "distance {distance}: com weight {w}, expected {expected}");
    }
    // Without weight_beyond the weight is com.weight at every distance.
    for distance in [0.4, 0.9, 1.4] {
        assert_eq!(tick_toward_distance(untimed(), distance).status().com_weight, WbcSettings::default().com.weight);
    }
    // The weight is the one the QP solves with: a far target gives another solution.
    let flat = tick_toward_distance(untimed(), 1.2);
    let mut beyond = untimed();
    beyond.com.weight_beyond = Some(300.0);
    let heavy = tick_toward_distance(beyond, 1.2);
    let nv = Robot::wqm().unwrap().model.nv();
    let dv = (flat.solution().rows(0, nv) - heavy.solution().rows(0, nv)).norm();
    assert!(dv > 1e-6, "the weight beyond reach left the accelerations alone ({dv})");
}
