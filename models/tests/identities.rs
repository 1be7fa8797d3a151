//! Identities of rigid-body dynamics and finite-difference checks of every Jacobian.

mod common;

use common::{models, random_state, rng};
use nalgebra::{DMatrix, DVector, Matrix6xX};
use wqm_models::spatial::log3;
use wqm_models::*;

const STATES: usize = 5;

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(1);
        for _ in 0..STATES {
            let (q, _, _) = random_state(&model, &mut r);
            let m = crba(&model, &mut data, &q).unwrap().clone();
            assert_eq!(m, m.transpose(), "{name}: M is not symmetric");
            let eig = m.clone().symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "{name}: M has eigenvalue {}", eig.min());
        }
    }
}

#[test]
fn rnea_at_zero_acceleration_is_nonlinear_effects_and_rnea_is_m_a_plus_h() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(2);
        let zero = DVector::zeros(model.nv());
        for _ in 0..STATES {
            let (q, v, a) = random_state(&model, &mut r);
            let h = nonlinear_effects(&model, &mut data, &q, &v).unwrap().clone();
            let tau0 = rnea(&model, &mut data, &q, &v, &zero).unwrap().clone();
            assert!((&tau0 - &h).norm() < 1e-10, "{name}: RNEA(q, v, 0) != h");
            let m = crba(&model, &mut data, &q).unwrap().clone();
            let tau = rnea(&model, &mut data, &q, &v, &a).unwrap().clone();
            assert!((&tau - (&m * &a + &h)).norm() < 1e-9, "{name}: RNEA(q, v, a) != M a + h");
        }
    }
}

#[test]
fn mass_matrix_columns_are_rnea_of_unit_accelerations_minus_gravity() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(3);
        let zero = DVector::zeros(model.nv());
        let (q, _, _) = random_state(&model, &mut r);
        let m = crba(&model, &mut data, &q).unwrap().clone();
        let g = generalized_gravity(&model, &mut data, &q).unwrap().clone();
        for i in 0..model.nv() {
            let mut e = zero.clone();
            e[i] = 1.0;
            let col = rnea(&model, &mut data, &q, &zero, &e).unwrap() - &g;
            assert!((col - m.column(i)).norm() < 1e-10, "{name}: column {i}");
        }
    }
}

#[test]
fn kinetic_energy_half_v_m_v_equals_sum_over_bodies() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(4);
        for _ in 0..STATES {
            let (q, v, _) = random_state(&model, &mut r);
            let m = crba(&model, &mut data, &q).unwrap().clone();
            let ke = kinetic_energy(&model, &mut data, &q, &v).unwrap();
            let quad = 0.5 * v.dot(&(&m * &v));
            assert!((ke - quad).abs() < 1e-10 * quad.max(1.0), "{name}: {ke} vs {quad}");
        }
    }
}

#[test]
fn generalized_gravity_is_com_jacobian_transpose_times_weight() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(5);
        let (q, _, _) = random_state(&model, &mut r);
        let g = generalized_gravity(&model, &mut data, &q).unwrap().clone();
        let jcom = jacobian_center_of_mass(&model, &mut data, &q).unwrap().clone();
        let weight = -model.gravity * model.total_mass();
        assert!((g - jcom.transpose() * weight).norm() < 1e-10, "{name}");
    }
}

/// Placement of every frame at `q`.
fn placements_at(model: &Model, data: &mut Data, q: &DVector<f64>) -> Vec<SE3> {
    forward_kinematics(model, data, q).unwrap();
    update_frame_placements(model, data);
    data.o_m_f.clone()
}

fn stepped(model: &Model, q: &DVector<f64>, dir: &DVector<f64>, h: f64) -> DVector<f64> {
    let mut out = q.clone();
    integrate(model, q, dir, h, &mut out).unwrap();
    out
}

#[test]
fn frame_jacobians_match_finite_differences() {
    let h = 1e-6;
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(6);
        let (q, _, _) = random_state(&model, &mut r);
        compute_all_terms(&model, &mut data, &q, &DVector::zeros(model.nv())).unwrap();
        let jac: Vec<Matrix6xX<f64>> = (0..model.frames().len())
            .map(|f| {
                let mut j = Matrix6xX::zeros(model.nv());
                frame_jacobian(&model, &data, f, ReferenceFrame::LocalWorldAligned, &mut j).unwrap();
                j
            })
            .collect();
        let jcom = data.com_jacobian.clone();
        for k in 0..model.nv() {
            let mut e = DVector::zeros(model.nv());
            e[k] = 1.0;
            let qp = stepped(&model, &q, &e, h);
            let qm = stepped(&model, &q, &e, -h);
            let plus = placements_at(&model, &mut data, &qp);
            let minus = placements_at(&model, &mut data, &qm);
            for (f, frame) in model.frames().iter().enumerate() {
                let lin = (plus[f].translation - minus[f].translation) / (2.0 * h);
                let ang = log3(&(plus[f].rotation * minus[f].rotation.transpose())) / (2.0 * h);
                for r in 0..3 {
                    assert!((jac[f][(r, k)] - lin[r]).abs() < 1e-6, "{name} {} J lin[{r},{k}]", frame.name);
                    assert!((jac[f][(r + 3, k)] - ang[r]).abs() < 1e-6, "{name} {} J ang[{r},{k}]", frame.name);
                }
            }
            let cp = center_of_mass(&model, &mut data, &qp).unwrap();
            let cm = center_of_mass(&model, &mut data, &qm).unwrap();
            let dc = (cp - cm) / (2.0 * h);
            for r in 0..3 {
                assert!((jcom[(r, k)] - dc[r]).abs() < 1e-6, "{name} Jcom[{r},{k}]");
            }
        }
    }
}

#[test]
fn local_jacobian_is_the_rotated_world_aligned_one_and_gives_the_frame_twist() {
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(7);
        let (q, v, _) = random_state(&model, &mut r);
        compute_all_terms(&model, &mut data, &q, &v).unwrap();
        let mut lwa = Matrix6xX::zeros(model.nv());
        let mut local = Matrix6xX::zeros(model.nv());
        let mut world = Matrix6xX::zeros(model.nv());
        for f in 0..model.frames().len() {
            frame_jacobian(&model, &data, f, ReferenceFrame::LocalWorldAligned, &mut lwa).unwrap();
            frame_jacobian(&model, &data, f, ReferenceFrame::Local, &mut local).unwrap();
            frame_jacobian(&model, &data, f, ReferenceFrame::World, &mut world).unwrap();
            let rt = data.o_m_f[f].rotation.transpose();
            let mut rotated = lwa.clone();
            for k in 0..model.nv() {
                let l = rt * lwa.fixed_view::<3, 1>(0, k);
                let a = rt * lwa.fixed_view::<3, 1>(3, k);
                rotated.fixed_view_mut::<3, 1>(0, k).copy_from(&l);
                rotated.fixed_view_mut::<3, 1>(3, k).copy_from(&a);
            }
            assert!((&rotated - &local).norm() < 1e-12, "{name} frame {f}");
            for (jac, reference) in [
                (&lwa, ReferenceFrame::LocalWorldAligned),
                (&local, ReferenceFrame::Local),
                (&world, ReferenceFrame::World),
            ] {
                let twist = frame_velocity(&model, &data, f, reference).to_vector();
                assert!((jac * &v - twist).norm() < 1e-10, "{name} frame {f} {reference:?}: J v != twist");
            }
        }
    }
}

#[test]
fn jdot_v_matches_the_finite_difference_of_j_v_along_the_motion() {
    let h = 1e-6;
    for (name, model) in models() {
        let mut data = Data::new(&model);
        let mut r = rng(8);
        for _ in 0..3 {
            let (q, v, _) = random_state(&model, &mut r);
            forward_kinematics_velocity(&model, &mut data, &q, &v).unwrap();
            update_frame_placements(&model, &mut data);
            let jdv: Vec<_> = (0..model.frames().len())
                .map(|f| frame_classical_acceleration(&model, &data, f, ReferenceFrame::LocalWorldAligned).to_vector())
                .collect();
            let jv_at = |data: &mut Data, qs: &DVector<f64>| {
                compute_all_terms(&model, data, qs, &v).unwrap();
                let mut j = Matrix6xX::zeros(model.nv());
                (0..model.frames().len())
                    .map(|f| {
                        frame_jacobian(&model, data, f, ReferenceFrame::LocalWorldAligned, &mut j).unwrap();
                        &j * &v
                    })
                    .collect::<Vec<_>>()
            };
            let plus = jv_at(&mut data, &stepped(&model, &q, &v, h));
            let minus = jv_at(&mut data, &stepped(&model, &q, &v, -h));
            for f in 0..model.frames().len() {
                let fd = (plus[f] - minus[f]) / (2.0 * h);
                let err = (fd - jdv[f]).amax();
                assert!(err < 1e-5, "{name} frame {}: |Jdot v - FD| = {err:e}", model.frames()[f].name);
            }
        }
    }
}

#[test]
fn integrate_and_difference_are_inverse() {
    for (name, model) in models() {
        let mut r = rng(9);
        let (q, v, _) = random_state(&model, &mut r);
        let q1 = stepped(&model, &q, &v, 0.7);
        let mut back = DVector::zeros(model.nv());
        difference(&model, &q, &q1, &mut back).unwrap();
        assert!((back - &v * 0.7).norm() < 1e-9, "{name}");
        let quat_norm = q1.rows(3, 4).norm();
        assert!((quat_norm - 1.0).abs() < 1e-12, "{name}: integrate left the manifold");
    }
}

#[test]
fn free_body_momentum_is_conserved_by_the_dynamics() {
    // Without gravity and torques, the spatial momentum of the robot about the world origin is
    // constant: check d/dt (sum_i oXi* I_i v_i) = 0 along vdot = -M^-1 h by finite differences.
    for (name, mut model) in models() {
        model.gravity = nalgebra::Vector3::zeros();
        let mut data = Data::new(&model);
        let mut r = rng(10);
        let (q, v, _) = random_state(&model, &mut r);
        let momentum = |data: &mut Data, q: &DVector<f64>, v: &DVector<f64>| {
            forward_kinematics_velocity(&model, data, q, v).unwrap();
            let mut total = Force::zero();
            for (i, b) in model.bodies().iter().enumerate() {
                total = total.add(&data.o_m_i[i].act_force(&b.inertia.mul_motion(&data.v[i])));
            }
            total.to_vector()
        };
        let m: DMatrix<f64> = crba(&model, &mut data, &q).unwrap().clone();
        let hv = nonlinear_effects(&model, &mut data, &q, &v).unwrap().clone();
        let vdot = m.cholesky().unwrap().solve(&(-hv));
        let dt = 1e-6;
        let (mut qp, mut qm) = (q.clone(), q.clone());
        integrate(&model, &q, &v, dt, &mut qp).unwrap();
        integrate(&model, &q, &v, -dt, &mut qm).unwrap();
        let dp = (momentum(&mut data, &qp, &(&v + &vdot * dt)) - momentum(&mut data, &qm, &(&v - &vdot * dt))) / (2.0 * dt);
        assert!(dp.amax() < 1e-5, "{name}: momentum drifts at {:e}", dp.amax());
    }
}
