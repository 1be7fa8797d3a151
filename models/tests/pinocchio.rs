//! Cross-check of every algorithm against Pinocchio (fixtures from `tools/pin_fixtures.py`).
//!
//! The fixtures key everything by joint name in Pinocchio's order; the test maps names onto our
//! model, so it checks our joint numbering as well as the numbers (to 1e-9).

use nalgebra::{DVector, Matrix6xX};
use serde_json::Value;
use wqm_models::*;

const TOL: f64 = 1e-9;

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= TOL * b.abs().max(1.0), "{what}: ours {a} vs pinocchio {b} (diff {:e})", a - b);
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

fn mat_of(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().expect("rows").iter().map(vec_of).collect()
}

struct Case {
    model: Model,
    fixture: Value,
    /// Our v index for each Pinocchio v index.
    perm: Vec<usize>,
}

impl Case {
    fn new(model: Model, fixture: &str) -> Self {
        let fixture: Value = serde_json::from_str(fixture).expect("fixture JSON");
        let names: Vec<String> =
            fixture["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap().to_string()).collect();
        assert_eq!(names.len(), model.joints().len(), "joint count");
        let mut perm: Vec<usize> = (0..6).collect();
        for n in &names {
            perm.push(model.joint(n).unwrap_or_else(|e| panic!("{e}")).idx_v);
        }
        Self { model, fixture, perm }
    }

    fn state(&self, s: &Value) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
        let mut q = self.model.neutral();
        let base = vec_of(&s["base"]);
        for i in 0..7 {
            q[i] = base[i];
        }
        for (k, x) in vec_of(&s["joint_positions"]).iter().enumerate() {
            q[self.perm[6 + k] + 1] = *x; // idx_q = idx_v + 1
        }
        let mut v = DVector::zeros(self.model.nv());
        let mut a = DVector::zeros(self.model.nv());
        for (k, x) in vec_of(&s["v"]).iter().enumerate() {
            v[self.perm[k]] = *x;
        }
        for (k, x) in vec_of(&s["a"]).iter().enumerate() {
            a[self.perm[k]] = *x;
        }
        (q, v, a)
    }

    fn check_vector(&self, ours: &DVector<f64>, reference: &Value, what: &str) {
        for (k, x) in vec_of(reference).iter().enumerate() {
            close(ours[self.perm[k]], *x, &format!("{what}[{k}]"));
        }
    }

    fn run(&self) {
        let model = &self.model;
        let mut data = Data::new(model);
        close(model.total_mass(), self.fixture["total_mass"].as_f64().unwrap(), "total mass");
        for (si, s) in self.fixture["states"].as_array().unwrap().iter().enumerate() {
            let (q, v, a) = self.state(s);
            let m = crba(model, &mut data, &q).unwrap().clone();
            for (i, row) in mat_of(&s["mass_matrix"]).iter().enumerate() {
                for (j, x) in row.iter().enumerate() {
                    close(m[(self.perm[i], self.perm[j])], *x, &format!("state {si} M[{i},{j}]"));
                }
            }
            let h = nonlinear_effects(model, &mut data, &q, &v).unwrap().clone();
            self.check_vector(&h, &s["nonlinear_effects"], &format!("state {si} h"));
            let g = generalized_gravity(model, &mut data, &q).unwrap().clone();
            self.check_vector(&g, &s["gravity"], &format!("state {si} g"));
            let tau = rnea(model, &mut data, &q, &v, &a).unwrap().clone();
            self.check_vector(&tau, &s["rnea"], &format!("state {si} rnea"));
            let com = center_of_mass(model, &mut data, &q).unwrap();
            for (r, x) in vec_of(&s["com"]).iter().enumerate() {
                close(com[r], *x, &format!("state {si} com[{r}]"));
            }
            let jcom = jacobian_center_of_mass(model, &mut data, &q).unwrap().clone();
            for (r, row) in mat_of(&s["com_jacobian"]).iter().enumerate() {
                for (k, x) in row.iter().enumerate() {
                    close(jcom[(r, self.perm[k])], *x, &format!("state {si} Jcom[{r},{k}]"));
                }
            }
            let ke = kinetic_energy(model, &mut data, &q, &v).unwrap();
            close(ke, s["kinetic_energy"].as_f64().unwrap(), &format!("state {si} kinetic energy"));

            // The one-pass tick must agree with the separate algorithms.
            compute_all_terms(model, &mut data, &q, &v).unwrap();
            assert!((&data.mass_matrix - &m).norm() < 1e-12);
            assert!((&data.nle - &h).norm() < 1e-12);
            assert!((&data.gravity - &g).norm() < 1e-12);
            assert!((&data.com_jacobian - &jcom).norm() < 1e-12);

            let mut jac = Matrix6xX::zeros(model.nv());
            let frames = s["frames"].as_object().unwrap();
            assert_eq!(frames.len(), model.frames().len(), "every link is a frame");
            for (name, f) in frames {
                let id = model.frame_id(name).unwrap_or_else(|e| panic!("{e}"));
                let o_m_f = &data.o_m_f[id];
                for (r, x) in vec_of(&f["position"]).iter().enumerate() {
                    close(o_m_f.translation[r], *x, &format!("state {si} {name} position[{r}]"));
                }
                for (r, row) in mat_of(&f["rotation"]).iter().enumerate() {
                    for (c, x) in row.iter().enumerate() {
                        close(o_m_f.rotation[(r, c)], *x, &format!("state {si} {name} R[{r},{c}]"));
                    }
                }
                frame_jacobian(model, &data, id, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
                for (r, row) in mat_of(&f["jacobian_world_aligned"]).iter().enumerate() {
                    for (k, x) in row.iter().enumerate() {
                        close(jac[(r, self.perm[k])], *x, &format!("state {si} {name} J[{r},{k}]"));
                    }
                }
                let acc = frame_classical_acceleration(model, &data, id, ReferenceFrame::LocalWorldAligned).to_vector();
                for (r, x) in vec_of(&f["jdot_v_world_aligned"]).iter().enumerate() {
                    close(acc[r], *x, &format!("state {si} {name} Jdot v[{r}]"));
                }
            }
        }
    }
}

#[test]
fn wqm_matches_pinocchio() {
    let robot = Robot::wqm().unwrap();
    Case::new(robot.model, include_str!("fixtures/pinocchio_wqm.json")).run();
}

#[test]
fn branchy_robot_with_fixed_prismatic_and_continuous_joints_matches_pinocchio() {
    let model = Model::from_urdf_str(include_str!("urdf/branchy.urdf")).unwrap();
    Case::new(model, include_str!("fixtures/pinocchio_branchy.json")).run();
}

#[test]
fn wqm_joint_order_is_pinocchio_order() {
    // Not only mappable by name: for the default robot the order itself is Pinocchio's, so that
    // users can compare vectors index by index.
    let robot = Robot::wqm().unwrap();
    let fixture: Value = serde_json::from_str(include_str!("fixtures/pinocchio_wqm.json")).unwrap();
    let names: Vec<String> =
        fixture["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap().to_string()).collect();
    assert_eq!(robot.model.joint_names(), names);
}
