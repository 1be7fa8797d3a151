//! Inference of the seed-sized student actor (125-512-256-128-22, Elu) at batch 1 with tract,
//! and the rest of a policy call: observation assembly (93 terms + a history frame, with the
//! forward kinematics they need), also behind a command horizon with a target beyond it, and the
//! PD of all 22 joints; one step of the RFM reward
//! (22 joints, 6 arm joints), without and with the hold factor.
//! Run: `cargo bench -p wqm-policy --bench policy_step`; `tools/bench_onnx.py` puts the inference
//! median next to onnxruntime's on the same file.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use wqm_models::{Controller, EeCommand, Measurement, Robot, SE3};
use wqm_policy::rfm::{Rfm, RfmInput, RfmSettings};
use wqm_policy::{Contract, Network, PolicyController};

fn benches(c: &mut Criterion) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let mut net = Network::load(format!("{dir}/seed_actor.onnx")).expect("fixture");
    let obs: Vec<f32> = (0..125).map(|i| ((i as f32) * 0.37).sin()).collect();
    c.bench_function("seed_actor_inference", |b| b.iter(|| black_box(net.run(&[&obs]).expect("run")[0][0])));

    let robot = Robot::wqm().expect("robot");
    let contract = Contract::seed_default(&robot).expect("contract");
    let student = Network::load(format!("{dir}/seed_student.onnx")).expect("fixture");
    let mut ctrl = PolicyController::new("rfm", &robot, contract, student, None).expect("controller");
    let q = robot.pose_q("stand").expect("stand");
    let v = nalgebra::DVector::from_fn(robot.model.nv(), |i, _| 0.1 * (i as f64).sin());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::identity(), eps_ref: 0.5 };
    c.bench_function("observation_assembly", |b| {
        b.iter(|| {
            ctrl.assemble(&m, &command, true);
            ctrl.assemble(&m, &command, false);
            black_box(ctrl.observation()[0])
        })
    });
    // The same with a command horizon and a target beyond it (the carrot on the bearing).
    let mut contract = Contract::seed_default(&robot).expect("contract");
    contract.config.command_horizon_m = Some(1.5);
    let student = Network::load(format!("{dir}/seed_student.onnx")).expect("fixture");
    let mut far_ctrl = PolicyController::new("rfm", &robot, contract, student, None).expect("controller");
    let far = EeCommand { world_from_target: SE3::new(nalgebra::Matrix3::identity(), nalgebra::Vector3::new(4.0, 3.0, 0.6)), eps_ref: 9.0 };
    c.bench_function("observation_assembly_horizon", |b| {
        b.iter(|| {
            far_ctrl.assemble(&m, &far, true);
            far_ctrl.assemble(&m, &far, false);
            black_box(far_ctrl.observation()[0])
        })
    });
    // Between policy steps a call is the PD alone (9 of 10 calls at decimation 10): measured
    // with a decimation so large that only the first call steps the policy.
    let mut contract = Contract::seed_default(&robot).expect("contract");
    contract.config.decimation = usize::MAX;
    let student = Network::load(format!("{dir}/seed_student.onnx")).expect("fixture");
    let mut pd_only = PolicyController::new("rfm", &robot, contract, student, None).expect("controller");
    let mut tau = vec![0.0; 22];
    pd_only.control(&m, &command, &mut tau);
    c.bench_function("pd_between_policy_steps", |b| {
        b.iter(|| {
            pd_only.control(&m, &command, &mut tau);
            black_box(tau[0])
        })
    });

    let arm_q = [0.1, -0.7, 1.5, 0.05, -0.8, 0.02];
    let arm_static = [0.0, -0.8, 1.6, 0.0, -0.8, 0.0];
    let action: Vec<f64> = (0..22).map(|i| 0.1 * (i as f64).cos()).collect();
    let torque: Vec<f64> = (0..22).map(|i| 5.0 * (i as f64 * 0.3).sin()).collect();
    let qdot: Vec<f64> = (0..22).map(|i| 0.2 * (i as f64 * 0.7).cos()).collect();
    let limit = vec![50.0; 22];
    let input = RfmInput {
        d_p: 0.04,
        d_theta_frobenius: 0.08,
        eps_ref: 0.3,
        all_wheels_contact: true,
        collision: false,
        alive: true,
        arm_q: &arm_q,
        arm_q_static: &arm_static,
        action: Some(&action),
        tau: &torque,
        qdot: &qdot,
        tau_limit: &limit,
        base_angular_velocity_sq: 0.01,
        base_linear_velocity_xy_sq: 0.02,
        projected_gravity_xy_sq: 0.001,
        nominal_dev_m: 0.05,
        target_bearing_rad: 1.2,
        wheel_load_share: 0.2,
    };
    for (name, settings) in [
        ("rfm_step", RfmSettings::default()),
        ("rfm_step_hold", RfmSettings { hold_velocity_sq: Some(0.01), ..RfmSettings::default() }),
        ("rfm_step_pace", RfmSettings { pace_weight: 1.0, ..RfmSettings::default() }),
        ("rfm_step_face", RfmSettings { face_bearing_sq: Some(1.0), ..RfmSettings::default() }),
        ("rfm_step_support", RfmSettings { support_load_sq: Some(0.05), ..RfmSettings::default() }),
    ] {
        let mut rfm = Rfm::new(settings, 0.65).expect("settings");
        // The reference moves from step to step (a sawtooth over 100 steps), so that the pace
        // term is computed, not skipped as at rest.
        let mut k = 0u32;
        c.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % 100;
                let x = RfmInput { eps_ref: 3.0 - 0.01 * f64::from(k), ..input };
                black_box(rfm.step(black_box(&x)).total)
            })
        });
    }
}

criterion_group!(policy_step, benches);
criterion_main!(policy_step);
