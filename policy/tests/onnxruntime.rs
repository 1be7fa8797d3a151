//! tract runs the export styles our users bring exactly as onnxruntime does (fixtures from
//! `tools/onnx_fixtures.py`), within 1e-5.

use serde_json::Value;
use wqm_policy::*;

fn fixture(name: &str) -> (Network, Value) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let net = Network::load(format!("{dir}/{name}.onnx")).unwrap_or_else(|e| panic!("{name}: {e}"));
    let data: Value = serde_json::from_str(&std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap()).unwrap();
    (net, data)
}

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()).collect()
}

/// Runs every sample of the fixture and compares the first output with onnxruntime's.
fn check(name: &str) -> Network {
    let (mut net, data) = fixture(name);
    let inputs: Vec<Vec<Vec<f32>>> = net.inputs.iter().map(|i| rows(&data["inputs"][&i.name])).collect();
    let expected = rows(&data["outputs"][&net.outputs[0].name]);
    assert_eq!(inputs[0].len(), expected.len());
    let mut worst: f32 = 0.0;
    for (s, want) in expected.iter().enumerate() {
        let sample: Vec<&[f32]> = inputs.iter().map(|rows| rows[s].as_slice()).collect();
        let got = &net.run(&sample).unwrap()[0];
        assert_eq!(got.len(), want.len());
        for (a, b) in got.iter().zip(want) {
            worst = worst.max((a - b).abs() / b.abs().max(1.0));
        }
    }
    println!("{name}: worst difference to onnxruntime {worst:e}");
    assert!(worst < 1e-5, "{name}: tract differs from onnxruntime by {worst}");
    net
}

#[test]
fn rsl_rl_export_with_baked_normaliser_and_dynamic_batch_matches_onnxruntime() {
    let net = check("rsl_rl");
    assert_eq!(net.opset, 18);
    assert_eq!(net.inputs[0].dims, vec!["batch".to_string(), "48".to_string()]);
    assert_eq!(net.inputs[0].shape, vec![None, Some(48)]);
    assert_eq!(net.outputs[0].name, "actions");
    assert_eq!(net.metadata.get("policy_dt").map(String::as_str), Some("0.02"));
    assert!(net.operators.contains(&"Gemm".to_string()) && net.operators.contains(&"Elu".to_string()));
}

#[test]
fn isaaclab_export_opset_11_matmul_tanh_matches_onnxruntime() {
    let net = check("isaaclab");
    assert_eq!(net.opset, 11);
    assert_eq!(net.inputs[0].shape, vec![Some(1), Some(40)]);
}

#[test]
fn student_as_one_graph_with_two_inputs_matches_onnxruntime() {
    let net = check("student");
    assert_eq!(net.inputs.iter().map(|i| i.name.as_str()).collect::<Vec<_>>(), vec!["obs", "history"]);
    assert_eq!(net.input_index("history").unwrap(), 1);
    assert!(net.input_index("hist").unwrap_err().to_string().contains("obs, history"));
}

#[test]
fn student_as_two_files_equals_the_single_graph() {
    let mut encoder = check("encoder");
    let mut actor = check("actor");
    let (mut student, data) = fixture("student");
    let obs = rows(&data["inputs"]["obs"]).remove(0);
    let history = rows(&data["inputs"]["history"]).remove(0);
    let latent = encoder.run(&[&history]).unwrap().remove(0);
    let two_files = actor.run(&[&obs, &latent]).unwrap().remove(0);
    let one_graph = student.run(&[&obs, &history]).unwrap().remove(0);
    for (a, b) in two_files.iter().zip(&one_graph) {
        assert!((a - b).abs() < 1e-5);
    }
}

#[test]
fn the_seed_sized_actor_matches_onnxruntime() {
    let net = check("seed_actor");
    assert_eq!((net.inputs[0].features, net.outputs[0].features), (125, 22));
}

#[test]
fn bad_files_and_bad_inputs_are_clear_errors() {
    let err = Network::from_bytes(b"definitely not a protobuf").unwrap_err().to_string();
    assert!(err.contains("not an ONNX model"), "{err}");
    let err = Network::load("/nonexistent/policy.onnx").unwrap_err().to_string();
    assert!(err.contains("/nonexistent/policy.onnx"), "{err}");
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
    let err = Network::load(format!("{dir}/unsupported.onnx")).unwrap_err().to_string();
    assert!(err.contains("unsupported.onnx") && err.contains("WqmMadeUpOp") && err.contains("tested: Gemm"), "{err}");
    let (mut net, _) = fixture("isaaclab");
    let err = net.run(&[&[0.0; 39]]).unwrap_err().to_string();
    assert!(err.contains("'obs'") && err.contains("39 values given, expected 40"), "{err}");
    let err = net.run(&[&[0.0; 40], &[0.0; 1]]).unwrap_err().to_string();
    assert!(err.contains("2 given, the network takes 1"), "{err}");
}
