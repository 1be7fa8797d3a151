//! The simulator integrates the model's dynamics: in the air it accelerates as M^-1 (tau - h).

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wqm_models::*;
use wqm_sim::*;

fn random_state(model: &Model, rng: &mut ChaCha8Rng, height: f64) -> (DVector<f64>, DVector<f64>) {
    let mut q = model.neutral();
    q[2] = height;
    let quat: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
    let n = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
    for i in 0..4 {
        q[3 + i] = quat[i] / n;
    }
    for j in model.joints() {
        let lo = j.limits.lower.max(-3.0);
        let hi = j.limits.upper.min(3.0);
        q[j.idx_q] = rng.random_range(lo..=hi);
    }
    let v = DVector::from_fn(model.nv(), |_, _| rng.random_range(-1.0..1.0));
    (q, v)
}

#[test]
fn state_round_trips_through_the_simulator() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..5 {
        let (q, v) = random_state(&robot.model, &mut rng, 3.0);
        sim.set_state(&q, &v).unwrap();
        let (q2, v2) = sim.state();
        let mut dq = DVector::zeros(robot.model.nv());
        difference(&robot.model, &q, &q2, &mut dq).unwrap();
        assert!(dq.amax() < 1e-9, "q error {}", dq.amax());
        assert!((&v2 - &v).amax() < 1e-9, "v error {}", (&v2 - &v).amax());
        // The Rapier bodies sit where the model's forward kinematics puts them.
        let mut data = Data::new(&robot.model);
        forward_kinematics(&robot.model, &mut data, &q).unwrap();
        update_frame_placements(&robot.model, &mut data);
        let ee = sim.readout().world_from_ee;
        let ee_model = data.o_m_f[robot.ids.ee_frame];
        assert!((ee.translation - ee_model.translation).norm() < 1e-9);
        assert!((ee.rotation - ee_model.rotation).norm() < 1e-9);
    }
}

#[test]
fn in_the_air_generalized_acceleration_is_m_inverse_tau_minus_h() {
    let robot = Robot::wqm().unwrap();
    let model = &robot.model;
    let mut data = Data::new(model);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // Rapier treats the Coriolis term semi-implicitly, so the step's mean acceleration differs
    // from the instantaneous one by O(dt): check the value and the first-order convergence.
    let mut errors = Vec::new();
    for dt in [1e-3, 1e-4] {
        let settings = SimSettings { dt_s: dt, joint_dynamics: false, ..SimSettings::default() };
        let mut sim = Sim::new(&robot, settings, Terrain::Flat).unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..5 {
            let (q, v) = random_state(model, &mut rng, 5.0);
            let tau: Vec<f64> = model.joints().iter().map(|j| rng.random_range(-0.5..0.5) * j.limits.effort).collect();
            sim.set_state(&q, &v).unwrap();
            sim.step(&tau).unwrap();
            let (_, v1) = sim.state();
            let measured = (&v1 - &v) / dt;
            let m = crba(model, &mut data, &q).unwrap().clone();
            let h = nonlinear_effects(model, &mut data, &q, &v).unwrap().clone();
            let mut t = DVector::zeros(model.nv());
            for (k, j) in model.joints().iter().enumerate() {
                t[j.idx_v] = tau[k];
            }
            let expected = m.cholesky().unwrap().solve(&(t - h));
            let err = (&measured - &expected).amax() / expected.amax().max(1.0);
            worst = worst.max(err);
        }
        println!("dt {dt}: worst relative acceleration error {worst:.3e}");
        errors.push(worst);
    }
    assert!(errors[0] < 1e-2, "dt 1e-3: relative acceleration error {}", errors[0]);
    assert!(errors[1] < 1e-3, "dt 1e-4: relative acceleration error {}", errors[1]);
    assert!(errors[1] < errors[0] / 5.0, "no first-order convergence: {errors:?}");
}
