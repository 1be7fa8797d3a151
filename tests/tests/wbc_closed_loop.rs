//! The whole-body QP controllers in closed loop with the shared simulator: the claims of the
//! wbc issue, for both the weighted and the hierarchical controller.

use nalgebra::Vector3;
use wqm_models::{spatial::log3, Controller, EeCommand, Measurement, Robot, SE3};
use wqm_sim::{Push, Sim, SimSettings, Terrain};
use wqm_wbc::{Mode, SolverOutcome, WbcController, WbcSettings};

/// What a closed-loop run saw.
#[derive(Debug, Default)]
struct Run {
    fallbacks: usize,
    first_fallback: Option<String>,
    /// Ticks whose hierarchy stopped at a failed lower level (`SolverOutcome::Truncated`).
    truncated: usize,
    first_truncated: Option<String>,
    failed: Option<String>,
    worst_torque_ratio: f64,
    /// (t, position error, rotation error) per tick.
    errors: Vec<(f64, f64, f64)>,
    final_base: Vector3<f64>,
    start_base: Vector3<f64>,
    /// Solver iterations and the controller's wall time per tick.
    solves: Vec<(u32, f64)>,
}

fn run(mode: Mode, seconds: f64, target: impl Fn(f64) -> EeCommand, push: Option<Push>) -> Run {
    run_with(mode, settings(), seconds, target, push)
}

fn run_with(mode: Mode, settings: WbcSettings, seconds: f64, target: impl Fn(f64) -> EeCommand, push: Option<Push>) -> Run {
    run_from(mode, settings, None, seconds, target, push)
}

/// [`run_with`] from the stand pose with `offset = (k, dq)` added to `q[k]`.
fn run_from(
    mode: Mode,
    settings: WbcSettings,
    offset: Option<(usize, f64)>,
    seconds: f64,
    target: impl Fn(f64) -> EeCommand,
    push: Option<Push>,
) -> Run {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    let mut q0 = robot.pose_q("stand").unwrap();
    if let Some((k, dq)) = offset {
        q0[k] += dq;
    }
    sim.set_state(&q0, &nalgebra::DVector::zeros(robot.model.nv())).unwrap();
    if let Some(p) = push {
        sim.add_push(p);
    }
    let mut ctrl = WbcController::new(&robot, mode, settings).unwrap();
    let (mut q, mut v) = sim.state();
    let mut tau = vec![0.0; robot.model.joints().len()];
    let mut out = Run { start_base: Vector3::new(q[0], q[1], q[2]), ..Run::default() };
    {
        let (contact, _) = sim.wheel_contacts();
        ctrl.reset(&Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact });
    }
    let steps = (seconds / sim.settings().dt_s).round() as usize;
    for _ in 0..steps {
        sim.state_into(&mut q, &mut v);
        let (contact, _) = sim.wheel_contacts();
        let t = sim.time_s();
        let command = target(t);
        let m = Measurement { t_s: t, q: &q, v: &v, wheel_contact: &contact };
        if let wqm_models::ControlStatus::Fallback(why) = ctrl.control(&m, &command, &mut tau) {
            out.fallbacks += 1;
            if out.first_fallback.is_none() {
                let td = ctrl.tick_data();
                let slip: Vec<String> = td.contacts.iter().map(|c| format!("{}:{:.3?}", c.active, c.velocity.as_slice())).collect();
                let mut vr: f64 = 0.0;
                let mut worst = String::new();
                for j in robot.model.joints() {
                    let r = v[j.idx_v].abs() / j.limits.velocity;
                    if r > vr { vr = r; worst = j.name.clone(); }
                }
                eprintln!("fallback at {t:.3}: {why}; contacts {slip:?}; worst velocity ratio {vr:.2} at {worst}");
            }
            out.first_fallback.get_or_insert(format!("t = {t:.3}: {why}"));
        }
        if ctrl.status().outcome == SolverOutcome::Truncated {
            out.truncated += 1;
            out.first_truncated.get_or_insert(format!("t = {t:.3}: {:?}", ctrl.status().truncated));
        }
        out.solves.push((ctrl.status().iterations, ctrl.status().tick_time_s));
        for (x, j) in tau.iter().zip(robot.model.joints()) {
            assert!(x.is_finite());
            out.worst_torque_ratio = out.worst_torque_ratio.max(x.abs() / j.limits.effort);
        }
        sim.step(&tau).unwrap();
        let r = sim.readout();
        let e_p = (command.world_from_target.translation - r.world_from_ee.translation).norm();
        let e_r = log3(&(command.world_from_target.rotation * r.world_from_ee.rotation.transpose())).norm();
        out.errors.push((r.t_s, e_p, e_r));
        if let Some(f) = r.failure {
            out.failed = Some(format!("t = {:.3}: {f:?}", r.t_s));
            break;
        }
    }
    let mut it: Vec<u32> = out.solves.iter().map(|s| s.0).collect();
    it.sort();
    let mut st: Vec<f64> = out.solves.iter().map(|s| s.1).collect();
    st.sort_by(f64::total_cmp);
    if !it.is_empty() {
        eprintln!(
            "{mode:?}: iterations median {} max {}, tick time median {:.0} us p99 {:.0} us max {:.0} us, fallbacks {}, truncated {} (first {:?})",
            it[it.len() / 2],
            it[it.len() - 1],
            st[st.len() / 2] * 1e6,
            st[st.len() * 99 / 100] * 1e6,
            st[st.len() - 1] * 1e6,
            out.fallbacks,
            out.truncated,
            out.first_truncated
        );
    }
    let (q, _) = sim.state();
    out.final_base = Vector3::new(q[0], q[1], q[2]);
    out
}

/// Default settings without the solver's wall-time limit, so that the outcome of a test never
/// depends on how loaded the machine is (the iteration limit still bounds every solve).
fn settings() -> WbcSettings {
    let mut s = WbcSettings::default();
    s.solver.time_limit_s = 1.0;
    s
}

/// The EE pose the simulator starts from (the stand pose).
fn start_ee() -> SE3 {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    sim.set_state(&robot.pose_q("stand").unwrap(), &nalgebra::DVector::zeros(robot.model.nv())).unwrap();
    sim.readout().world_from_ee
}

/// The seed's SE(3) distance `a1 d_theta + a2 d_p` with a1 = 1, a2 = 2.
fn se3_distance(a: &SE3, b: &SE3) -> f64 {
    log3(&(a.rotation * b.rotation.transpose())).norm() + 2.0 * (a.translation - b.translation).norm()
}

fn command_with_schedule(start: SE3, target: SE3, speed: f64) -> impl Fn(f64) -> EeCommand {
    let eps_0 = se3_distance(&start, &target);
    move |t| EeCommand { world_from_target: target, eps_ref: (eps_0 - speed * t).max(0.0) }
}

fn mean_errors(r: &Run, from_s: f64) -> (f64, f64) {
    let tail: Vec<_> = r.errors.iter().filter(|e| e.0 >= from_s).collect();
    let n = tail.len().max(1) as f64;
    (tail.iter().map(|e| e.1).sum::<f64>() / n, tail.iter().map(|e| e.2).sum::<f64>() / n)
}

fn check_clean(mode: Mode, r: &Run) {
    assert!(r.failed.is_none(), "{mode:?}: {:?}", r.failed);
    assert_eq!(r.fallbacks, 0, "{mode:?}: {:?}", r.first_fallback);
    assert_eq!(r.truncated, 0, "{mode:?}: {:?}", r.first_truncated);
    assert!(r.worst_torque_ratio <= 1.0 + 1e-12);
}

fn stand_still(mode: Mode) {
    let ee = start_ee();
    let r = run(mode, 10.0, |_| EeCommand { world_from_target: ee, eps_ref: 0.0 }, None);
    check_clean(mode, &r);
    let drift = (r.final_base - r.start_base).norm();
    let (_, e_p, e_r) = *r.errors.last().unwrap();
    eprintln!("{mode:?} stand: drift {drift:.4} m ({:?}), EE error {e_p:.4} m {e_r:.4} rad", r.final_base - r.start_base);
    assert!(drift < 0.02, "{mode:?}: base drifted {drift} m");
    assert!(e_p < 0.01 && e_r < 0.02, "{mode:?}: EE error {e_p} m {e_r} rad");
}

fn reach_and_hold(mode: Mode) {
    let start = start_ee();
    let rot = wqm_models::spatial::exp3(&Vector3::new(0.2, -0.25, 0.3));
    let target = SE3::new(rot * start.rotation, start.translation + Vector3::new(0.12, 0.15, -0.1));
    let r = run(mode, 6.0, command_with_schedule(start, target, 0.5), None);
    check_clean(mode, &r);
    let (e_p, e_r) = mean_errors(&r, 4.0);
    eprintln!("{mode:?} reach: hold error over the last 2 s {e_p:.4} m {e_r:.4} rad");
    assert!(e_p < 0.01 && e_r < 0.02, "{mode:?}: hold error {e_p} m {e_r} rad");
}

fn follow_circle(mode: Mode) {
    let start = start_ee();
    // A horizontal circle at the EE's height, centred a little toward the trunk so that the
    // whole circle lies inside the arm's joint limits from the stand pose (a vertical circle
    // forward of the EE takes arm_j3 to its limit at the top and arm_j5 near its own).
    let centre = start.translation + Vector3::new(-0.1, 0.0, 0.0);
    let radius = 0.15;
    let omega = 2.0 * std::f64::consts::PI * 0.2;
    let rot = start.rotation;
    let circle = move |t: f64| EeCommand {
        world_from_target: SE3::new(rot, centre + radius * Vector3::new((omega * t).cos(), (omega * t).sin(), 0.0)),
        eps_ref: 0.0,
    };
    let r = run(mode, 8.0, circle, None);
    eprintln!("{mode:?} circle: first fallback {:?}", r.first_fallback);
    check_clean(mode, &r);
    // One full period after 3 s of settling onto the circle.
    let worst = r.errors.iter().filter(|e| e.0 >= 3.0).map(|e| e.1).fold(0.0, f64::max);
    let (mean, _) = mean_errors(&r, 3.0);
    eprintln!("{mode:?} circle: position error over one period max {worst:.4} m mean {mean:.4} m");
    assert!(worst < 0.02, "{mode:?}: circle error {worst} m");
}

fn reach_behind(mode: Mode) {
    let start = start_ee();
    let target = SE3::new(start.rotation, start.translation + Vector3::new(-3.0, 0.0, 0.0));
    let r = run(mode, 20.0, command_with_schedule(start, target, 0.5), None);
    check_clean(mode, &r);
    let (e_p, e_r) = mean_errors(&r, 19.0);
    eprintln!("{mode:?} behind: base moved {:?}, final error {e_p:.4} m {e_r:.4} rad", r.final_base - r.start_base);
    assert!(e_p < 0.02 && e_r < 0.05, "{mode:?}: error {e_p} m {e_r} rad at the end");
}

/// Starts for the turning tests: the stand pose, and the stand pose with one joint moved by
/// 1 µrad (q indices of the left front and left hind wheel angles). A turn that succeeds only
/// from the exact stand pose is luck, not a property of the controller: the hierarchy with
/// skid steering completed the half turn from the stand pose but fell from each of four such
/// starts (these two wheels and the two hind hips' flexion).
const STARTS: [Option<(usize, f64)>; 3] = [None, Some((10, 1e-6)), Some((14, -1e-6))];

fn reach_aside(mode: Mode) {
    let start = start_ee();
    let target = SE3::new(start.rotation, start.translation + Vector3::new(0.0, 3.0, 0.0));
    for offset in STARTS {
        let r = run_from(mode, settings(), offset, 25.0, command_with_schedule(start, target, 0.5), None);
        let (e_p, e_r) = mean_errors(&r, 24.0);
        eprintln!(
            "{mode:?} aside from {offset:?}: failed {:?} fallbacks {} base moved {:?}, final error {e_p:.4} m {e_r:.4} rad",
            r.failed,
            r.fallbacks,
            r.final_base - r.start_base
        );
        check_clean(mode, &r);
        assert!(e_p < 0.05 && e_r < 0.1, "{mode:?} from {offset:?}: error {e_p} m {e_r} rad at the end");
    }
}

fn turn_around(mode: Mode) {
    let start = start_ee();
    // 3 m behind with the gripper pointing backward: the robot turns half a revolution.
    let back = wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, std::f64::consts::PI)) * start.rotation;
    let target = SE3::new(back, start.translation + Vector3::new(-3.0, 0.0, 0.0));
    for offset in STARTS {
        let r = run_from(mode, settings(), offset, 25.0, command_with_schedule(start, target, 0.5), None);
        let (e_p, e_r) = mean_errors(&r, 24.0);
        eprintln!(
            "{mode:?} turn around from {offset:?}: failed {:?} fallbacks {} base moved {:?}, final error {e_p:.4} m {e_r:.4} rad",
            r.failed,
            r.fallbacks,
            r.final_base - r.start_base
        );
        // Allowed: 1 fallback tick in 1 000 (measured for the weighted controller: 0 or 1 of
        // 12 500, depending on the start).
        assert!(r.failed.is_none(), "{mode:?} from {offset:?}: {:?}", r.failed);
        assert!(r.fallbacks * 1000 <= r.errors.len(), "{mode:?} from {offset:?}: {} fallback ticks, first {:?}", r.fallbacks, r.first_fallback);
        assert!(r.worst_torque_ratio <= 1.0 + 1e-12);
        assert!(e_p < 0.05 && e_r < 0.1, "{mode:?} from {offset:?}: error {e_p} m {e_r} rad at the end");
    }
}

fn survive_push(mode: Mode) {
    let ee = start_ee();
    let push = Push { start_s: 1.0, duration_s: 0.2, force_n: [0.0, 50.0, 0.0], torque_nm: [0.0; 3] };
    let r = run(mode, 4.0, |_| EeCommand { world_from_target: ee, eps_ref: 0.0 }, Some(push));
    check_clean(mode, &r);
    let worst = r.errors.iter().map(|e| e.1).fold(0.0, f64::max);
    let (_, e_p, _) = *r.errors.last().unwrap();
    eprintln!("{mode:?} push: largest EE deviation {worst:.4} m, after 2.8 s {e_p:.4} m");
    assert!(e_p < 0.02, "{mode:?}: EE did not recover: {e_p} m");
}

#[test]
fn wqp_stands_still_for_ten_seconds() {
    stand_still(Mode::Weighted);
}

#[test]
fn hqp_stands_still_for_ten_seconds() {
    stand_still(Mode::Hierarchical);
}

#[test]
fn wqp_reaches_and_holds_a_6d_target() {
    reach_and_hold(Mode::Weighted);
}

#[test]
fn hqp_reaches_and_holds_a_6d_target() {
    reach_and_hold(Mode::Hierarchical);
}

#[test]
fn wqp_follows_a_spatial_circle() {
    follow_circle(Mode::Weighted);
}

#[test]
fn hqp_follows_a_spatial_circle() {
    follow_circle(Mode::Hierarchical);
}

#[test]
fn wqp_reaches_a_target_three_metres_behind() {
    reach_behind(Mode::Weighted);
}

#[test]
fn hqp_reaches_a_target_three_metres_behind() {
    reach_behind(Mode::Hierarchical);
}

#[test]
fn wqp_survives_a_50_n_push() {
    survive_push(Mode::Weighted);
}

#[test]
fn hqp_survives_a_50_n_push() {
    survive_push(Mode::Hierarchical);
}

// A target to the side asks for a quarter turn: the robot turns by skid steering (the wheels
// slide, see wqm_wbc::skid), drives, and manipulates. Both controllers on their defaults (skid
// steering on in both), each from the three [`STARTS`].
//
// With `wheel_placement.weight` at its old 5 the weighted controller completed it from some
// starts only. Measured from eight starts (the stand pose and seven with one joint moved by
// 1 µrad: q[8], q[10], q[12], q[14], q[16], q[20], q[26]): 5 of 8 on the published Rapier
// 0.36.1, 2 of 8 on the vendored one with the sparse mass matrix (the same arithmetic,
// trajectories equal to 1e-14 over 3 s when they do not branch). Every failure was the same:
// facing the target with the gripper asked along +x, the arm twists about 80 degrees; from
// D = 0.3 the two right wheels carried only their 10 N force floor and the left ones the whole
// weight (the left hips abducted to -0.9 rad), until a left leg gave way and the base hit the
// ground at 10.9-11.5 s. With the weight at 10 (the default now) it succeeded from 7 of the 8
// starts with every QP solved by Clarabel (q[8] moved fails), and from 5 of 8 with the direct
// solve first (`solver.direct_first`, the default; q[8], q[12], q[14] moved fail). The direct
// solve gives the same optimum as Clarabel to its tolerance, so the runs part by round-off.
// Every failure is the same: at D = 0.3-0.1 the hind wheels carry only their force floor while
// the arm reaches forward, the robot pitches onto its front wheels and the EE hits the ground
// at 10.7-10.8 s. The centre-of-mass task (`com`, weight 30, the default now) keeps the
// centre of mass over the wheels: the turn succeeds from 8 of 8 starts (1.0-1.1 cm, 0.014 rad
// at the end).
#[test]
fn wqp_reaches_a_target_three_metres_to_the_side_by_turning() {
    reach_aside(Mode::Weighted);
}

// The hierarchy solves its sliding ticks as the weighted controller's one QP
// (`skid.hierarchy_turns = "weighted"`, the default). Measured from the eight starts above:
// the quarter turn and the half turn succeed from 8 of 8 each (0.5-0.9 cm, 0.005-0.008 rad at
// the end). With its levels on sliding ticks (`"levels"`) the quarter turn succeeded from 5 of
// 8 (the EE or the base hit the ground at 2.4-3.9 s) and the half turn fell from 4 of 4
// starts moved by 1 µrad; on rolling contacts only (`skid.hierarchical = false`) it turns only
// as far as its legs twist, and both turns end in a collision.
#[test]
fn hqp_reaches_a_target_three_metres_to_the_side_by_turning() {
    reach_aside(Mode::Hierarchical);
}

#[test]
fn wqp_turns_around_to_a_target_behind_pointing_backward() {
    turn_around(Mode::Weighted);
}

#[test]
fn hqp_turns_around_to_a_target_behind_pointing_backward() {
    turn_around(Mode::Hierarchical);
}
