//! One whole-body control tick's worth of model work on the wqm robot, and its parts.
//!
//! `tick` is what the WBC needs per control step: forward kinematics of all frames with
//! velocities, M, h, the joint Jacobians, and the world-aligned Jacobian and classical Jdot v of
//! the EE and the four wheel-centre frames. `tick_all_terms` adds g, the centre of mass and its
//! Jacobian (`compute_all_terms`). Run: `cargo bench -p wqm-models --bench model_tick`.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Matrix6xX};
use std::hint::black_box;
use wqm_models::*;

fn state(robot: &Robot) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let model = &robot.model;
    let mut q = robot.pose_q("stand").expect("stand pose");
    // A generic state: tilted base, joints off their nominal values, all velocities non-zero.
    q[3] = 0.05;
    q[4] = -0.03;
    q[6] = (1.0f64 - 0.05 * 0.05 - 0.03 * 0.03).sqrt();
    for j in model.joints() {
        q[j.idx_q] += 0.1 * ((j.idx_q as f64) * 0.7).sin();
    }
    let v = DVector::from_fn(model.nv(), |i, _| 0.3 * ((i as f64) * 1.3).cos());
    let a = DVector::from_fn(model.nv(), |i, _| 0.5 * ((i as f64) * 0.9).sin());
    (q, v, a)
}

fn benches(c: &mut Criterion) {
    let robot = Robot::wqm().expect("embedded robot");
    let model = &robot.model;
    let mut data = Data::new(model);
    let (q, v, a) = state(&robot);
    let frames: Vec<usize> = std::iter::once(robot.ids.ee_frame).chain(robot.ids.wheel_centers.iter().copied()).collect();
    let mut jac = Matrix6xX::zeros(model.nv());

    c.bench_function("tick", |b| {
        b.iter(|| {
            forward_kinematics_velocity(model, &mut data, &q, &v).unwrap();
            update_frame_placements(model, &mut data);
            compute_joint_jacobians(model, &mut data);
            crba(model, &mut data, &q).unwrap();
            nonlinear_effects(model, &mut data, &q, &v).unwrap();
            let mut acc = 0.0;
            for &f in &frames {
                frame_jacobian(model, &data, f, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
                acc += frame_classical_acceleration(model, &data, f, ReferenceFrame::LocalWorldAligned).linear.z;
            }
            black_box((acc, jac[(0, 0)]))
        })
    });
    c.bench_function("tick_all_terms", |b| {
        b.iter(|| {
            compute_all_terms(model, &mut data, &q, &v).unwrap();
            let mut acc = 0.0;
            for &f in &frames {
                frame_jacobian(model, &data, f, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
                acc += frame_classical_acceleration(model, &data, f, ReferenceFrame::LocalWorldAligned).linear.z;
            }
            black_box((acc, jac[(0, 0)]))
        })
    });
    c.bench_function("forward_kinematics_frames", |b| {
        b.iter(|| {
            forward_kinematics(model, &mut data, &q).unwrap();
            update_frame_placements(model, &mut data);
            black_box(data.o_m_f[0].translation.x)
        })
    });
    c.bench_function("crba", |b| b.iter(|| black_box(crba(model, &mut data, &q).unwrap()[(0, 0)])));
    c.bench_function("rnea", |b| b.iter(|| black_box(rnea(model, &mut data, &q, &v, &a).unwrap()[0])));
    c.bench_function("nonlinear_effects", |b| b.iter(|| black_box(nonlinear_effects(model, &mut data, &q, &v).unwrap()[0])));
}

criterion_group!(model_tick, benches);
criterion_main!(model_tick);
