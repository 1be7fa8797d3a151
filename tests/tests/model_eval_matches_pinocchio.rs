//! End to end: what `wqm model eval` reports for the embedded robot equals Pinocchio's numbers
//! (the committed fixture of `tools/pin_fixtures.py`), index by index, without any mapping.

use serde_json::Value;
use wqm_compare::model_cmd;

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn model_eval_of_the_embedded_robot_equals_pinocchio() {
    let fixture: Value = serde_json::from_str(include_str!("../../models/tests/fixtures/pinocchio_wqm.json")).unwrap();
    let loaded = model_cmd::load(None).unwrap();
    let model = &loaded.model;
    for s in fixture["states"].as_array().unwrap() {
        // The embedded robot's joint order is Pinocchio's, so the fixture state is our q directly.
        let mut q = vec_of(&s["base"]);
        q.extend(vec_of(&s["joint_positions"]));
        let v = vec_of(&s["v"]);
        let e = model_cmd::eval(model, &q, Some(&v), None).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        for (row, reference) in e.mass_matrix.iter().zip(s["mass_matrix"].as_array().unwrap()) {
            assert!(row.iter().zip(vec_of(reference)).all(|(a, b)| close(*a, b)));
        }
        assert!(e.nonlinear_effects.iter().zip(vec_of(&s["nonlinear_effects"])).all(|(a, b)| close(*a, b)));
        assert!(e.gravity.iter().zip(vec_of(&s["gravity"])).all(|(a, b)| close(*a, b)));
        for (name, f) in s["frames"].as_object().unwrap() {
            let ours = &e.frames[name];
            assert!(ours.position.iter().zip(vec_of(&f["position"])).all(|(a, b)| close(*a, b)), "{name}");
            for (row, reference) in ours.jacobian_world_aligned.iter().zip(f["jacobian_world_aligned"].as_array().unwrap()) {
                assert!(row.iter().zip(vec_of(reference)).all(|(a, b)| close(*a, b)), "{name} J");
            }
            assert!(ours.jdot_v_world_aligned.iter().zip(vec_of(&f["jdot_v_world_aligned"])).all(|(a, b)| close(*a, b)), "{name} Jdot v");
        }
    }
}
