//! The `wqm model` commands as a user runs them.

mod common;
use common::*;

use std::process::Command;

use serde_json::Value;

fn stand_q() -> String {
    let (ok, out, err) = wqm(&["model", "info", "--json"]);
    assert!(ok, "{err}");
    let info: Value = serde_json::from_str(&out).unwrap();
    let q: Vec<String> = info["poses"]["stand"].as_array().unwrap().iter().map(|x| x.to_string()).collect();
    q.join(",")
}

#[test]
fn model_info_json_describes_the_embedded_robot_from_any_folder() {
    let out = Command::new(env!("CARGO_BIN_EXE_wqm"))
        .args(["model", "info", "--json"])
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap();
    assert!(out.status.success());
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["nq"], 29);
    assert_eq!(info["nv"], 28);
    assert_eq!(info["joint_names"].as_array().unwrap().len(), 22);
    assert_eq!(info["joint_groups"]["wheel"].as_array().unwrap().len(), 4);
    assert_eq!(info["joint_groups"]["arm"][0], "arm_j1");
    assert!((info["total_mass_kg"].as_f64().unwrap() - 55.9175).abs() < 1e-9);
    let frames: Vec<&str> = info["frames"].as_array().unwrap().iter().map(|f| f["name"].as_str().unwrap()).collect();
    for f in ["ee", "flange", "imu", "LF_wheel_center", "RH_wheel_center"] {
        assert!(frames.contains(&f), "{f} missing");
    }
    let haa = &info["joints"][0];
    assert_eq!((haa["name"].as_str(), haa["lower"].as_f64(), haa["effort"].as_f64()), (Some("LF_HAA"), Some(-0.87), Some(80.0)));
    assert!(info["joints"][3]["lower"].is_null(), "continuous wheel has no position limit");
}

#[test]
fn model_info_table_lists_joints_in_model_order() {
    let (ok, out, _) = wqm(&["model", "info"]);
    assert!(ok);
    let lf = out.find("LF_HAA").unwrap();
    let arm = out.find("arm_j6").unwrap();
    assert!(lf < arm && out.contains("55.9175 kg"));
}

#[test]
fn model_eval_json_has_the_documented_keys_and_shapes() {
    let q = stand_q();
    let (ok, out, err) = wqm(&["model", "eval", "--q", &q, "--frames", "ee,LF_wheel_center", "--json"]);
    assert!(ok, "{err}");
    let e: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(e["joint_names"].as_array().unwrap().len(), 22);
    let m = e["mass_matrix"].as_array().unwrap();
    assert_eq!((m.len(), m[0].as_array().unwrap().len()), (28, 28));
    assert_eq!(e["nonlinear_effects"].as_array().unwrap().len(), 28);
    // At rest h = g, and the base carries the weight.
    assert_eq!(e["nonlinear_effects"], e["gravity"]);
    assert!((e["gravity"][2].as_f64().unwrap() - 55.9175 * 9.81).abs() < 1e-9);
    let frames = e["frames"].as_object().unwrap();
    assert_eq!(frames.len(), 2);
    let wheel = &frames["LF_wheel_center"];
    assert!((wheel["position"][2].as_f64().unwrap() - 0.127).abs() < 1e-9, "wheel centre one radius above ground");
    assert_eq!(wheel["quaternion_xyzw"].as_array().unwrap().len(), 4);
    let j = wheel["jacobian_world_aligned"].as_array().unwrap();
    assert_eq!((j.len(), j[0].as_array().unwrap().len()), (6, 28));
    assert_eq!(wheel["jdot_v_world_aligned"].as_array().unwrap().len(), 6);
}

#[test]
fn model_eval_without_frames_reports_all_of_them_and_accepts_velocities() {
    let q = stand_q();
    let v = vec!["0.1"; 28].join(",");
    let (ok, out, err) = wqm(&["model", "eval", "--q", &q, "--v", &v, "--json"]);
    assert!(ok, "{err}");
    let e: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(e["frames"].as_object().unwrap().len(), 32);
    assert_ne!(e["nonlinear_effects"], e["gravity"]);
}

#[test]
fn negative_values_work_in_both_spellings() {
    let mut q: Vec<String> = stand_q().split(',').map(str::to_string).collect();
    q[0] = "-0.1".to_string();
    let q = q.join(",");
    let (ok_space, a, err) = wqm(&["model", "eval", "--q", &q, "--frames", "ee", "--json"]);
    assert!(ok_space, "{err}");
    let eq = format!("--q={q}");
    let (ok_eq, b, err) = wqm(&["model", "eval", &eq, "--frames", "ee", "--json"]);
    assert!(ok_eq, "{err}");
    assert_eq!(a, b);
    let e: Value = serde_json::from_str(&a).unwrap();
    let x = e["frames"]["ee"]["position"][0].as_f64().unwrap();
    assert!((x - (0.5074 - 0.1)).abs() < 1e-3, "EE x {x}");
}

#[test]
fn wrong_lengths_are_refused_with_the_expected_length_and_joint_order() {
    let (ok, _, err) = wqm(&["model", "eval", "--q", "-0.1,0.2", "--json"]);
    assert!(!ok);
    assert!(err.contains("expected 29") && err.contains("qw, LF_HAA") && err.contains("arm_j6"), "{err}");
    let q = stand_q();
    let (ok, _, err) = wqm(&["model", "eval", "--q", &q, "--v", "1,2,3", "--json"]);
    assert!(!ok);
    assert!(err.contains("v has length 3, expected 28") && err.contains("LF_WHL"), "{err}");
    let (ok, _, err) = wqm(&["model", "eval", "--q", &q, "--frames", "hand", "--json"]);
    assert!(!ok && err.contains("unknown frame 'hand'") && err.contains("ee"), "{err}");
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests/urdf/branchy.urdf");
    let (ok, _, err) = wqm(&["model", "eval", "--urdf", urdf, "--q", "0,0,0,0,0,0,2,0,0,0,0,0,0,0"]);
    assert!(!ok && err.contains("unit norm"), "{err}");
}

#[test]
fn a_user_urdf_without_description_loads_with_its_joints() {
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests/urdf/branchy.urdf");
    let (ok, out, err) = wqm(&["model", "info", "--urdf", urdf, "--json"]);
    assert!(ok, "{err}");
    let info: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(info["nv"], 13);
    assert!(info["joint_groups"].as_object().unwrap().is_empty());
    let (ok, _, err) = wqm(&["model", "info", "--urdf", "/nonexistent/robot.urdf"]);
    assert!(!ok && err.contains("/nonexistent/robot.urdf"), "{err}");
}

#[test]
fn sim_run_writes_the_documented_columns_and_the_same_bytes_twice() {
    let dir = std::env::temp_dir().join(format!("wqm-sim-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
    for path in [&a, &b] {
        let (ok, _, err) = wqm(&["sim", "run", "--seconds", "0.2", "--terrain", "rough", "--seed", "3", "--out", path.to_str().unwrap()]);
        assert!(ok, "{err}");
        assert!(err.contains("real-time factor"), "{err}");
    }
    let (ta, tb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(ta, tb, "two runs with the same arguments differ");
    let text = String::from_utf8(ta).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&header[..8], &["t_s", "base_x_m", "base_y_m", "base_z_m", "base_qx", "base_qy", "base_qz", "base_qw"]);
    assert_eq!(header[8], "q_LF_HAA_rad");
    assert_eq!(header[29], "q_arm_j6_rad");
    assert_eq!(header[30], "fz_LF_wheel_center_n");
    assert_eq!(header.len(), 8 + 22 + 4);
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 100, "one row per 2 ms physics step");
    let last = rows.last().unwrap();
    assert!((last[3] - 0.51).abs() < 0.02, "base height {}", last[3]);
    let fz: f64 = last[30..34].iter().sum();
    assert!((fz - 55.9175 * 9.81).abs() < 0.1 * 55.9175 * 9.81, "wheels carry the weight: {fz}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sim_run_refuses_unknown_poses_and_terrains() {
    let (ok, _, err) = wqm(&["sim", "run", "--seconds", "0.01", "--pose", "sit"]);
    assert!(!ok && err.contains("stand") && err.contains("stow"), "{err}");
    let (ok, _, err) = wqm(&["sim", "run", "--seconds", "0.01", "--terrain", "lava"]);
    assert!(!ok && err.contains("flat, rough"), "{err}");
}

fn fixture(name: &str) -> String {
    format!("{}/../policy/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn policy_eval_writes_one_row_per_sample_matching_onnxruntime() {
    let data: Value = serde_json::from_str(&std::fs::read_to_string(fixture("rsl_rl.json")).unwrap()).unwrap();
    let dir = std::env::temp_dir().join(format!("wqm-policy-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let obs: Vec<String> = data["inputs"]["obs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","))
        .collect();
    let (inp, out) = (dir.join("obs.csv"), dir.join("actions.csv"));
    std::fs::write(&inp, obs.join("\n") + "\n").unwrap();
    let arg = format!("obs={}", inp.display());
    let (ok, _, err) = wqm(&["policy", "eval", &fixture("rsl_rl.onnx"), "--input", &arg, "--out", out.to_str().unwrap()]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<Vec<f64>> = text.lines().map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    let want = data["outputs"]["actions"].as_array().unwrap();
    assert_eq!(rows.len(), 5);
    for (row, w) in rows.iter().zip(want) {
        for (a, b) in row.iter().zip(w.as_array().unwrap()) {
            assert!((a - b.as_f64().unwrap()).abs() < 1e-5);
        }
    }
    // A missing input is named with what the network expects.
    let (ok, _, err) = wqm(&["policy", "eval", &fixture("student.onnx"), "--input", &arg]);
    assert!(!ok && err.contains("no --input for 'history'") && err.contains("history (700 features)"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn policy_inspect_reports_shapes_opset_and_metadata() {
    let (ok, out, err) = wqm(&["policy", "inspect", &fixture("rsl_rl.onnx"), "--json"]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["opset"], 18);
    assert_eq!(v["inputs"][0]["name"], "obs");
    assert_eq!(v["inputs"][0]["dims"][0], "batch");
    assert_eq!(v["outputs"][0]["features"], 12);
    assert_eq!(v["metadata"]["policy_dt"], "0.02");
    let (ok, _, err) = wqm(&["policy", "inspect", &fixture("rsl_rl.json")]);
    assert!(!ok && err.contains("not an ONNX model"), "{err}");
}

#[test]
fn policy_inspect_with_a_deploy_file_maps_every_joint_by_name() {
    // seed_student.toml sits beside seed_student.onnx and is found without --deploy.
    let (ok, out, err) = wqm(&["policy", "inspect", &fixture("seed_student.onnx"), "--json"]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let c = &v["contract"];
    assert_eq!(c["observation_dim"], 93);
    assert_eq!(c["history_frame_dim"], 81);
    let joints = c["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 22);
    assert_eq!(joints[3]["name"], "LF_WHL");
    assert_eq!(joints[3]["group"], "wheel");
    assert_eq!(joints[3]["kp"], 0.0);
    // A contract that disagrees with the network is refused with both numbers.
    let deploy = fixture("seed_student.toml");
    let (ok, _, err) = wqm(&["policy", "inspect", &fixture("rsl_rl.onnx"), "--deploy", &deploy]);
    assert!(!ok && err.contains("48") && err.contains("93"), "{err}");
}
