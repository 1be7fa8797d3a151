//! Physical claims about the simulated robot: momentum and energy in flight, standing, rolling,
//! skid steering, contact forces at rest, and determinism.

use nalgebra::{DVector, UnitQuaternion, Vector3};
use wqm_models::*;
use wqm_sim::*;

/// Holds the named pose with the robot's PD gains and drives the wheels at `wheel_rad_s`
/// (per wheel, wheel group order) for `seconds`; calls `each` after every step.
fn drive(sim: &mut Sim, robot: &Robot, pose: &str, wheel_rad_s: &[f64], seconds: f64, each: impl FnMut(&Sim)) {
    drive_with(sim, robot, pose, wheel_rad_s, JointPd::from_robot(robot).unwrap(), seconds, each)
}

/// As [`drive`], with the given PD instead of the robot's default one.
fn drive_with(sim: &mut Sim, robot: &Robot, pose: &str, wheel_rad_s: &[f64], pd: JointPd, seconds: f64, mut each: impl FnMut(&Sim)) {
    let mut ctrl = PoseHold::with_pd(robot, pose, pd).unwrap();
    ctrl.set_wheel_velocity(robot, wheel_rad_s);
    let (mut q, mut v) = sim.state();
    let mut tau = vec![0.0; robot.model.joints().len()];
    let steps = (seconds / sim.settings().dt_s).round() as usize;
    for _ in 0..steps {
        sim.state_into(&mut q, &mut v);
        ctrl.torques(&robot.model, &q, &v, &mut tau);
        sim.step(&tau).unwrap();
        each(sim);
    }
}

fn momentum(model: &Model, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) -> (Vector3<f64>, Vector3<f64>) {
    forward_kinematics_velocity(model, data, q, v).unwrap();
    let mut total = Force::zero();
    for (i, b) in model.bodies().iter().enumerate() {
        total = total.add(&data.o_m_i[i].act_force(&b.inertia.mul_motion(&data.v[i])));
    }
    (total.linear, total.angular)
}

#[test]
fn a_passive_floating_robot_conserves_momentum_and_its_energy_drift_is_bounded() {
    let mut robot = Robot::wqm().unwrap();
    robot.model.gravity = Vector3::zeros();
    let model = robot.model.clone();
    let settings = SimSettings { joint_dynamics: false, ..SimSettings::default() };
    let mut sim = Sim::new(&robot, settings, Terrain::Flat).unwrap();
    let mut q = robot.pose_q("stand").unwrap();
    q[2] = 5.0;
    let v = DVector::from_fn(model.nv(), |i, _| 0.5 * ((i as f64) * 1.7).sin());
    sim.set_state(&q, &v).unwrap();
    let mut data = Data::new(&model);
    let (p0, l0) = momentum(&model, &mut data, &q, &v);
    let e0 = kinetic_energy(&model, &mut data, &q, &v).unwrap();
    let zero = vec![0.0; model.joints().len()];
    let (mut max_dp, mut max_dl, mut max_de): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for _ in 0..2500 {
        sim.step(&zero).unwrap();
        let (q, v) = sim.state();
        let (p, l) = momentum(&model, &mut data, &q, &v);
        let e = kinetic_energy(&model, &mut data, &q, &v).unwrap();
        max_dp = max_dp.max((p - p0).norm() / p0.norm().max(1e-9));
        max_dl = max_dl.max((l - l0).norm() / l0.norm().max(1e-9));
        max_de = max_de.max((e - e0).abs() / e0);
    }
    println!("5 s passive flight: linear momentum {max_dp:.2e}, angular momentum {max_dl:.2e}, energy {max_de:.2e} (relative)");
    // Semi-implicit Euler in generalized coordinates conserves neither exactly; measured drifts are
    // about 2e-4 (momenta) and 7e-4 (energy) over 5 s at 2 ms.
    assert!(max_dp < 1e-3, "linear momentum drifts by {max_dp}");
    assert!(max_dl < 1e-3, "angular momentum drifts by {max_dl}");
    assert!(max_de < 5e-3, "energy drifts by {max_de}");
}

#[test]
fn the_robot_stands_ten_seconds_at_the_predicted_height_without_drifting() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    let predicted = robot.pose_q("stand").unwrap()[2];
    // Joint PD on every joint, the wheels held at their angle (parking brake), plus the static
    // feedforward of the stand pose.
    let mut pd = JointPd::from_robot(&robot).unwrap();
    pd.hold_wheels(&robot, 20.0);
    drive_with(&mut sim, &robot, "stand", &[0.0; 4], pd, 10.0, |_| {});
    let r = sim.readout();
    println!("stand: base z {:.4} (predicted {predicted:.4}), drift ({:.2e}, {:.2e})", r.q[2], r.q[0], r.q[1]);
    assert!(r.failure.is_none(), "{:?}", r.failure);
    assert!((r.q[2] - predicted).abs() < 0.01, "base height {} vs {predicted}", r.q[2]);
    assert!((r.q[0] * r.q[0] + r.q[1] * r.q[1]).sqrt() < 0.01, "drift {} {}", r.q[0], r.q[1]);
    assert!(r.wheel_contact.iter().all(|c| *c));
}

#[test]
fn wheel_normal_forces_at_rest_carry_the_weight() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    drive(&mut sim, &robot, "stand", &[0.0; 4], 2.0, |_| {});
    let r = sim.readout();
    let fz: f64 = r.wheel_normal_force_n.iter().map(|f| f.z).sum();
    let weight = robot.model.total_mass() * 9.81;
    println!("sum of wheel normal forces {fz:.2} N, weight {weight:.2} N");
    assert!((fz - weight).abs() < 0.02 * weight, "{fz} vs {weight}");
}

fn rolling_speed(shape: WheelShape) -> (f64, f64) {
    let robot = Robot::wqm().unwrap();
    let settings = SimSettings { wheel_shape: shape, ..SimSettings::default() };
    let mut sim = Sim::new(&robot, settings, Terrain::Flat).unwrap();
    let omega = 4.0;
    let mut x = Vec::new();
    let mut z = Vec::new();
    drive(&mut sim, &robot, "stand", &[omega; 4], 4.0, |s| {
        let (q, _) = s.state();
        x.push((s.time_s(), q[0], q[1]));
        z.push(q[2]);
    });
    // Mean speed over the last two seconds, after the wheels have spun up.
    let (t0, x0, _) = x[x.len() / 2];
    let (t1, x1, y1) = x[x.len() - 1];
    let speed = (x1 - x0) / (t1 - t0);
    let expected = omega * robot.spec.wheel_radius_m;
    let z_late = &z[z.len() / 2..];
    let jitter = z_late.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - z_late.iter().cloned().fold(f64::INFINITY, f64::min);
    println!("{shape:?} wheels: speed {speed:.4} m/s (omega r = {expected:.4}), lateral {y1:.4} m, height jitter {jitter:.2e} m");
    assert!(sim.readout().failure.is_none());
    ((speed - expected) / expected, jitter)
}

#[test]
fn constant_wheel_velocity_drives_straight_at_omega_r() {
    // The default ball wheels roll at omega r; cylinders (Rapier's contact on the rim edge) roll
    // measurably too fast and jitter more, which is why the default is the ball.
    let (ball, ball_jitter) = rolling_speed(WheelShape::Ball);
    let (cylinder, cylinder_jitter) = rolling_speed(WheelShape::Cylinder);
    assert!(ball.abs() < 0.05, "ball wheels: speed off by {:.1} %", ball * 100.0);
    assert!(ball.abs() < cylinder.abs() && ball_jitter < cylinder_jitter, "ball {ball} / {ball_jitter}, cylinder {cylinder} / {cylinder_jitter}");
}

#[test]
fn opposite_wheel_velocities_turn_the_robot_in_place() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    // Wheel order LF, LH, RF, RH: left backward, right forward turns left (positive yaw). Skid
    // steering slides the wheels sideways, which takes about 15 N m per wheel: far more than the
    // maker's damping-mode gain (0.6 N m s/rad) gives, so this drives the wheels with a velocity
    // gain of 4 N m s/rad. (The PD runs explicitly at the physics rate: kd dt / I_wheel must stay
    // below 2, i.e. kd < 9 N m s/rad at 2 ms for the 0.0093 kg m^2 wheel.) The compliant legs
    // shift load diagonally while the wheels slide, so the base wanders a little: measured 0.26 m
    // over a 0.6 rad turn.
    let w = 4.0;
    let mut pd = JointPd::from_robot(&robot).unwrap();
    for &j in &robot.ids.wheel {
        pd.kd[j] = 4.0;
    }
    let mut path = Vec::new();
    drive_with(&mut sim, &robot, "stand", &[-w, -w, w, w], pd, 3.0, |s| {
        let (q, _) = s.state();
        path.push((q[0] * q[0] + q[1] * q[1]).sqrt());
    });
    let r = sim.readout();
    let yaw_rate = r.v[5];
    let base = base_placement(&r.q);
    let yaw = base.rotation[(1, 0)].atan2(base.rotation[(0, 0)]);
    println!("skid steer: yaw {yaw:.3} rad after 3 s, yaw rate {yaw_rate:.3} rad/s, base at ({:.3}, {:.3})", r.q[0], r.q[1]);
    assert!(r.failure.is_none(), "{:?}", r.failure);
    assert!(yaw_rate > 0.1 && yaw > 0.4, "yaw rate {yaw_rate}, yaw {yaw}");
    let wander = path.iter().cloned().fold(0.0, f64::max);
    println!("skid steer: base origin stayed within {wander:.3} m of its start");
    assert!(wander < 0.35, "it drove away instead of turning in place ({wander} m)");
}

#[test]
fn issue_3_same_inputs_give_bit_identical_trajectories() {
    let run = || {
        let robot = Robot::wqm().unwrap();
        let terrain = Terrain::Rough { amplitude_m: 0.02, seed: 7, size_m: 10.0, resolution_m: 0.1 };
        let mut sim = Sim::new(&robot, SimSettings::default(), terrain).unwrap();
        let mut trace = Vec::new();
        drive(&mut sim, &robot, "stand", &[2.0, 2.0, 1.0, 1.0], 1.0, |s| {
            let (q, _) = s.state();
            trace.extend(q.iter().map(|x| x.to_bits()));
        });
        trace
    };
    let a = run();
    let b = run();
    assert_eq!(a.len(), b.len());
    assert!(a == b, "trajectories differ");
}

#[test]
fn a_fixed_base_stays_where_it_was_put_while_the_limbs_move() {
    let robot = Robot::wqm().unwrap();
    let settings = SimSettings { fixed_base: true, ..SimSettings::default() };
    let mut sim = Sim::new(&robot, settings, Terrain::Flat).unwrap();
    let mut q = robot.pose_q("stand").unwrap();
    q[2] = 1.5;
    let rot = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
    q[3] = rot.i;
    q[4] = rot.j;
    q[5] = rot.k;
    q[6] = rot.w;
    sim.set_state(&q, &DVector::zeros(robot.model.nv())).unwrap();
    let q0 = sim.state().0;
    // Zero torques: the legs and the arm swing under gravity, the trunk must not move.
    let zero = vec![0.0; robot.model.joints().len()];
    for _ in 0..500 {
        sim.step(&zero).unwrap();
    }
    let (q1, v1) = sim.state();
    for k in 0..7 {
        assert!((q1[k] - q0[k]).abs() < 1e-9, "base coordinate {k} moved: {} -> {}", q0[k], q1[k]);
    }
    assert!(v1.rows(0, 6).norm() < 1e-9, "base velocity {}", v1.rows(0, 6).transpose());
    let moved = (7..robot.model.nq()).map(|k| (q1[k] - q0[k]).abs()).fold(0.0, f64::max);
    assert!(moved > 0.05, "the unactuated limbs should swing under gravity (moved {moved} rad)");
}
