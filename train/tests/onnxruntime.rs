//! The trainer's ONNX exports run in onnxruntime as in tract and as in the trainer: fixtures
//! written by `cargo run -p wqm-train --example export_fixture` (a student: estimator and
//! actor) with onnxruntime's outputs from `tools/train_onnx_fixtures.py`, all within 1e-5.

use serde_json::Value;
use wqm_policy::Network;

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()).collect()
}

#[test]
fn the_exported_student_runs_in_tract_as_in_onnxruntime_and_in_the_trainer() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let read = |f: &str| -> Value { serde_json::from_str(&std::fs::read_to_string(format!("{dir}/{f}")).unwrap()).unwrap() };
    let (inputs, ort) = (read("student_inputs.json"), read("student_onnxruntime.json"));
    let mut est = Network::load(format!("{dir}/student_estimator.onnx")).unwrap();
    let mut actor = Network::load(format!("{dir}/student_actor.onnx")).unwrap();
    let (obs, history, trainer) = (rows(&inputs["obs"]), rows(&inputs["history"]), rows(&inputs["trainer_actions"]));
    let (ort_z, ort_actions) = (rows(&ort["z"]), rows(&ort["actions"]));
    assert_eq!(obs.len(), 6);
    let rel = |a: f32, b: f32| (a - b).abs() / b.abs().max(1.0);
    let (mut vs_ort, mut vs_trainer) = (0.0f32, 0.0f32);
    for s in 0..obs.len() {
        let z = est.run(&[&history[s]]).unwrap().swap_remove(0);
        for (a, b) in z.iter().zip(&ort_z[s]) {
            vs_ort = vs_ort.max(rel(*a, *b));
        }
        let a = actor.run(&[&obs[s], &z]).unwrap().swap_remove(0);
        assert_eq!(a.len(), 22);
        for ((x, o), t) in a.iter().zip(&ort_actions[s]).zip(&trainer[s]) {
            vs_ort = vs_ort.max(rel(*x, *o));
            vs_trainer = vs_trainer.max(rel(*x, *t));
        }
    }
    println!("tract vs onnxruntime {vs_ort:e}, vs the trainer {vs_trainer:e}");
    assert!(vs_ort < 1e-5, "tract and onnxruntime differ by {vs_ort:e}");
    assert!(vs_trainer < 1e-5, "tract and the trainer differ by {vs_trainer:e}");
}
