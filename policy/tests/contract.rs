//! The deploy contract is checked against the robot and the network at load, the observation is
//! assembled term by term as the seed defines it, and faults give a defined safe output.

use nalgebra::{DVector, Matrix3, Vector3};
use wqm_models::*;
use wqm_policy::*;

fn fixture(name: &str) -> Network {
    Network::load(format!("{}/tests/fixtures/{name}.onnx", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn seed_controller(robot: &Robot, net: &str) -> PolicyController {
    let contract = Contract::seed_default(robot).unwrap();
    PolicyController::new("rfm", robot, contract, fixture(net), None).unwrap()
}

/// A deploy TOML for the wqm with the policy's joint order reversed (Isaac Lab style orders
/// differ from URDF order: the contract maps by name).
fn reversed_toml(robot: &Robot) -> String {
    let mut names = robot.model.joint_names();
    names.reverse();
    let quoted: Vec<String> = names.iter().map(|n| format!("\"{n}\"")).collect();
    let stand = robot.pose_q("stand").unwrap();
    let default: Vec<String> = names.iter().map(|n| format!("{}", stand[robot.model.joint(n).unwrap().idx_q])).collect();
    let kp: Vec<&str> = names.iter().map(|n| if n.ends_with("WHL") { "0.0" } else { "50.0" }).collect();
    format!(
        r#"
decimation = 4
joint_names = [{}]
default_joint_pos = [{}]
kp = [{}]
kd = [{}]
history_length = 0
[action_scale]
leg = 0.25
arm = 0.5
wheel = 10.0
[[observation]]
name = "non_wheel_joint_pos"
dim = 18
[[observation]]
name = "projected_gravity"
scale = 2.0
[[observation]]
name = "command"
clip = 0.5
"#,
        quoted.join(", "),
        default.join(", "),
        kp.join(", "),
        vec!["1.0"; 22].join(", ")
    )
}

#[test]
fn the_seed_contract_has_the_seed_dimensions() {
    let robot = Robot::wqm().unwrap();
    let c = Contract::seed_default(&robot).unwrap();
    assert_eq!(c.obs_dim, 93, "o_t (81) + command (12)");
    assert_eq!(c.history_frame_dim, 81);
    assert_eq!(c.config.history_length * c.history_frame_dim, 810);
    assert_eq!(c.is_wheel.iter().filter(|w| **w).count(), 4);
}

#[test]
fn contract_errors_name_what_is_wrong() {
    let robot = Robot::wqm().unwrap();
    let good = reversed_toml(&robot);
    assert!(Contract::from_toml(&good, "deploy.toml", &robot).is_ok());
    let cases = [
        (good.replace("\"LF_HAA\"", "\"LF_HIP\""), "LF_HIP"),
        (good.replacen("\"arm_j6\", ", "", 1), "missing: arm_j6"),
        (good.replace("decimation = 4", "decimation = 4\ndecimaton = 3"), "decimaton"),
        (good.replace("dim = 18", "dim = 12"), "dimension 18"),
        (good.replace("kp = [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 0.0", "kp = [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 5.0"), "must be 0"),
        (good.replace("[action_scale]", "[action_scale]\nhead = 1.0"), "head"),
    ];
    for (text, expected) in cases {
        let err = Contract::from_toml(&text, "deploy.toml", &robot).unwrap_err().to_string();
        assert!(err.contains(expected) && err.contains("deploy.toml"), "expected '{expected}' in: {err}");
    }
}

#[test]
fn network_shapes_that_disagree_with_the_contract_are_refused_at_load() {
    let robot = Robot::wqm().unwrap();
    let contract = Contract::seed_default(&robot).unwrap();
    // The rsl_rl fixture takes 48 observations and gives 12 actions.
    let err = PolicyController::new("x", &robot, contract.clone(), fixture("rsl_rl"), None).unwrap_err().to_string();
    assert!(err.contains("48") && err.contains("93"), "{err}");
    // The student fixture has a history of 700, not 10 x 81.
    let err = PolicyController::new("x", &robot, contract, fixture("student"), None).unwrap_err().to_string();
    assert!(err.contains("700") && err.contains("810"), "{err}");
}

#[test]
fn the_observation_is_assembled_term_by_term() {
    let robot = Robot::wqm().unwrap();
    let contract = Contract::from_toml(&reversed_toml(&robot), "deploy.toml", &robot).unwrap();
    // A 93-input network is not needed to assemble: build the controller around a network whose
    // input matches this contract's 18 + 3 + 12 = 33 observations is not available, so check the
    // assembly through the seed contract below and the term layout of this one here.
    assert_eq!(contract.obs_dim, 33);
    assert_eq!(contract.joint_map[0], robot.model.joint_id("arm_j6").unwrap());

    let mut c = seed_controller(&robot, "seed_student");
    let model = &robot.model;
    let mut q = robot.pose_q("stand").unwrap();
    // Base at (1, 2, 0.5), yawed by +90 degrees.
    q[0] = 1.0;
    q[1] = 2.0;
    q[2] = 0.5;
    let h = std::f64::consts::FRAC_1_SQRT_2;
    q[3] = 0.0;
    q[4] = 0.0;
    q[5] = h;
    q[6] = h;
    q[model.joint("LF_HFE").unwrap().idx_q] = -0.5; // default -0.6
    q[model.joint("arm_j2").unwrap().idx_q] = -0.7; // default -0.8
    let mut v = DVector::zeros(model.nv());
    v[3] = 0.1;
    v[4] = -0.2;
    v[5] = 0.3;
    v[model.joint("RH_WHL").unwrap().idx_v] = 4.0;
    // Target 1 m in front of the base in world y, world-aligned.
    let command = EeCommand { world_from_target: SE3::new(Matrix3::identity(), Vector3::new(1.0, 3.0, 0.5)), eps_ref: 0.75 };
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    c.assemble(&m, &command, true);
    let o = c.observation().to_vec();
    let close = |a: f32, b: f64| (a as f64 - b).abs() < 1e-6;
    // Non-wheel joint positions relative to the defaults, model order without wheels: LF_HFE is
    // the second leg joint, arm_j2 the 14th non-wheel joint.
    assert!(close(o[1], 0.1) && close(o[13], 0.1), "{:?}", &o[..18]);
    assert!(o[..18].iter().enumerate().all(|(i, x)| i == 1 || i == 13 || x.abs() < 1e-6));
    // Joint velocities (22, model order): RH_WHL is joint 15.
    assert!(close(o[18 + 15], 4.0));
    // Base angular velocity and projected gravity (yaw only: straight down).
    let (w, g) = (18 + 22 + 3 + 9 + 22, 18 + 22 + 3 + 9 + 22 + 3);
    assert!(close(o[w], 0.1) && close(o[w + 1], -0.2) && close(o[w + 2], 0.3));
    assert!(close(o[g], 0.0) && close(o[g + 1], 0.0) && close(o[g + 2], -1.0));
    assert!(close(o[80], 0.75), "eps_ref");
    // Command in the base frame: R^T of a +90 degree yaw maps world y onto base x.
    let cmd = &o[81..93];
    let rot = [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    for k in 0..9 {
        assert!(close(cmd[k], rot[k]), "R*[{k}] = {}", cmd[k]);
    }
    assert!(close(cmd[9], 1.0) && close(cmd[10], 0.0) && close(cmd[11], 0.0), "{:?}", &cmd[9..]);
    // EE pose in the base frame does not depend on where the base is.
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q).unwrap();
    update_frame_placements(model, &mut data);
    let rel = data.o_m_f[robot.ids.base_frame].inverse().compose(&data.o_m_f[robot.ids.ee_frame]);
    for k in 0..3 {
        assert!(close(o[40 + k], rel.translation[k]));
    }
    assert!(close(o[43], rel.rotation[(0, 0)]) && close(o[44], rel.rotation[(0, 1)]) && close(o[51], rel.rotation[(2, 2)]));

    // A pitched base sees gravity tilted: R_y(0.3)^T [0, 0, -1] = [sin 0.3, 0, -cos 0.3].
    let (s, cth) = (0.15f64.sin(), 0.15f64.cos());
    q[3] = 0.0;
    q[4] = s;
    q[5] = 0.0;
    q[6] = cth;
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    c.assemble(&m, &command, true);
    let o = c.observation();
    assert!(close(o[g], 0.3f64.sin()) && close(o[g + 1], 0.0) && close(o[g + 2], -(0.3f64.cos())));
}

#[test]
fn the_policy_runs_at_its_decimation_and_gives_torques_within_limits() {
    let robot = Robot::wqm().unwrap();
    let mut c = seed_controller(&robot, "seed_student");
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::new(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.8)), eps_ref: 1.0 };
    c.reset(&m);
    let mut tau = vec![0.0; 22];
    let mut per_call = Vec::new();
    for _ in 0..20 {
        assert_eq!(c.control(&m, &command, &mut tau), ControlStatus::Ok);
        per_call.push(tau.clone());
        for (t, j) in tau.iter().zip(robot.model.joints()) {
            assert!(t.is_finite() && t.abs() <= j.limits.effort);
        }
    }
    // Same state: torques change only when the policy steps (calls 0 and 10), since the history
    // and last action enter the observation.
    assert_eq!(per_call[1], per_call[9]);
    assert_eq!(per_call[11], per_call[19]);
    assert!(per_call.iter().any(|t| t.iter().any(|x| x.abs() > 1e-3)));
}

#[test]
fn a_nan_action_holds_the_last_targets_then_damps() {
    let robot = Robot::wqm().unwrap();
    let mut c = seed_controller(&robot, "nan_actor");
    let q = robot.pose_q("stand").unwrap();
    let mut v = DVector::zeros(robot.model.nv());
    v[robot.model.joint("LF_KFE").unwrap().idx_v] = 1.0;
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::identity(), eps_ref: 0.0 };
    let mut tau = vec![0.0; 22];
    let status = c.control(&m, &command, &mut tau);
    assert!(matches!(&status, ControlStatus::Fallback(r) if r.contains("non-finite") && r.contains("holding")), "{status:?}");
    // Holding the default targets at the stand pose: only damping of the moving knee.
    let kfe = robot.model.joint_id("LF_KFE").unwrap();
    assert!((tau[kfe] + 4.5).abs() < 1e-9, "{}", tau[kfe]);
    for _ in 0..(HOLD_POLICY_STEPS * 10 + 1) {
        c.control(&m, &command, &mut tau);
    }
    let status = c.control(&m, &command, &mut tau);
    assert!(matches!(&status, ControlStatus::Fallback(_)));
    assert!(tau.iter().all(|t| t.is_finite()));
    assert!((tau[kfe] + 4.5).abs() < 1e-9);
}

#[test]
fn a_student_as_encoder_and_actor_files_runs_behind_the_same_contract() {
    let robot = Robot::wqm().unwrap();
    let contract = Contract::seed_default(&robot).unwrap();
    let mut c = PolicyController::new("rfm", &robot, contract, fixture("seed_actor_latent"), Some(fixture("seed_encoder"))).unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::identity(), eps_ref: 0.5 };
    let mut tau = vec![0.0; 22];
    assert_eq!(c.control(&m, &command, &mut tau), ControlStatus::Ok);
    assert!(tau.iter().any(|t| t.abs() > 1e-6));
    // An encoder with the wrong history size is refused at load.
    let contract = Contract::seed_default(&robot).unwrap();
    let err = PolicyController::new("rfm", &robot, contract, fixture("actor"), Some(fixture("encoder"))).unwrap_err().to_string();
    assert!(err.contains("700") && err.contains("810"), "{err}");
}

#[test]
fn the_contract_can_come_from_the_onnx_metadata() {
    let robot = Robot::wqm().unwrap();
    let text = std::fs::read_to_string(format!("{}/tests/fixtures/seed_student.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let mut metadata = std::collections::BTreeMap::new();
    metadata.insert("exporter".to_string(), "rsl_rl".to_string());
    assert!(Contract::from_metadata(&metadata, &robot).is_none());
    metadata.insert("deploy_toml".to_string(), text.clone());
    let whole = Contract::from_metadata(&metadata, &robot).unwrap().unwrap();
    assert_eq!(whole.obs_dim, 93);
    // Key by key: each top-level key of the deploy file with its TOML value.
    let file: toml::Table = toml::from_str(&text).unwrap();
    let mut keys = std::collections::BTreeMap::new();
    for (k, v) in &file {
        let value = match v {
            toml::Value::Table(t) => format!("{{ {} }}", t.iter().map(|(a, b)| format!("{a} = {b}")).collect::<Vec<_>>().join(", ")),
            other => other.to_string(),
        };
        keys.insert(k.clone(), value);
    }
    let by_key = Contract::from_metadata(&keys, &robot).unwrap().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(by_key.config, whole.config);
    keys.insert("decimation".to_string(), "0".to_string());
    let err = Contract::from_metadata(&keys, &robot).unwrap().unwrap_err().to_string();
    assert!(err.contains("ONNX metadata") && err.contains("decimation"), "{err}");
}

#[test]
fn observation_noise_is_bounded_and_reproducible_and_off_by_default() {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::identity(), eps_ref: 0.5 };
    let observe = |noise: Vec<(ObsKind, f64)>, seed: u64| {
        let mut c = seed_controller(&robot, "seed_student");
        c.set_options(PolicyOptions { noise, noise_seed: seed, latency_steps: 0 });
        c.assemble(&m, &command, true);
        c.observation().to_vec()
    };
    let clean = observe(vec![], 0);
    let noisy = observe(vec![(ObsKind::ProjectedGravity, 0.05)], 1);
    assert_eq!(noisy, observe(vec![(ObsKind::ProjectedGravity, 0.05)], 1));
    assert_ne!(noisy, observe(vec![(ObsKind::ProjectedGravity, 0.05)], 2));
    let g = 18 + 22 + 3 + 9 + 22 + 3;
    for k in 0..93 {
        let d = (noisy[k] - clean[k]).abs();
        if (g..g + 3).contains(&k) {
            assert!(d <= 0.05 + 1e-6);
        } else {
            assert_eq!(d, 0.0, "term {k} got noise");
        }
    }
    assert!((g..g + 3).any(|k| noisy[k] != clean[k]));
}

#[test]
fn latency_delays_the_new_targets_by_the_given_physics_steps() {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::zeros(robot.model.nv());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let command = EeCommand { world_from_target: SE3::identity(), eps_ref: 0.5 };
    let mut prompt = seed_controller(&robot, "seed_student");
    let mut late = seed_controller(&robot, "seed_student");
    late.set_options(PolicyOptions { latency_steps: 3, ..PolicyOptions::default() });
    let (mut a, mut b) = (vec![0.0; 22], vec![0.0; 22]);
    let mut prompt_torques = Vec::new();
    let mut late_torques = Vec::new();
    for _ in 0..6 {
        prompt.control(&m, &command, &mut a);
        late.control(&m, &command, &mut b);
        prompt_torques.push(a.clone());
        late_torques.push(b.clone());
    }
    // The first three calls of the late policy still hold the default pose: zero torque at the
    // stand pose at rest; from call 3 on it applies what the prompt one applied from call 0.
    for t in &late_torques[..3] {
        assert!(t.iter().all(|x| x.abs() < 1e-12));
    }
    assert!(prompt_torques[0].iter().any(|x| x.abs() > 1e-6));
    assert_eq!(late_torques[3], prompt_torques[0]);
}

/// The stand pose with the base at (1, 2, 0.5), yawed by +90 degrees.
fn yawed_stand(robot: &Robot) -> DVector<f64> {
    let mut q = robot.pose_q("stand").unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    q[0] = 1.0;
    q[1] = 2.0;
    q[2] = 0.5;
    q[5] = h;
    q[6] = h;
    q
}

#[test]
fn the_target_error_term_is_the_target_seen_from_the_ee_in_the_base_frame() {
    let robot = Robot::wqm().unwrap();
    let model = &robot.model;
    let mut config = Contract::seed_default(&robot).unwrap().config;
    config.observation = vec![ObsTerm { name: ObsKind::EeTargetError, dim: Some(6), scale: 1.0, clip: f64::INFINITY }];
    config.history_length = 0;
    let contract = Contract::resolve(config, &robot).unwrap();
    assert_eq!(contract.obs_dim, 6);
    let mut io = PolicyIo::new(&robot, contract);

    // Base at (1, 2, 0.5) yawed by +90 degrees, arm out of its default pose.
    let mut q = yawed_stand(&robot);
    q[model.joint("arm_j1").unwrap().idx_q] = 0.4;
    q[model.joint("arm_j5").unwrap().idx_q] = -0.3;
    let v = DVector::zeros(model.nv());
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q).unwrap();
    update_frame_placements(model, &mut data);
    let ee = data.o_m_f[robot.ids.ee_frame];

    // The target: the EE turned by 0.7 rad about world x, then moved by (0.2, -0.1, 0.3) in the
    // world. Seen from the yawed base, world x is base -y and world y is base +x.
    let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 0.7).into_inner();
    let target = SE3::new(turn * ee.rotation, ee.translation + Vector3::new(0.2, -0.1, 0.3));
    let command = EeCommand { world_from_target: target, eps_ref: 0.0 };
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    io.assemble(&m, &command, true);
    let o = io.observation();
    let expected = [-0.1, -0.2, 0.3, 0.0, -0.7, 0.0];
    for k in 0..6 {
        assert!((o[k] as f64 - expected[k]).abs() < 1e-6, "term [{k}] = {}, expected {}", o[k], expected[k]);
    }

    // On the target, the term is zero.
    io.assemble(&m, &EeCommand { world_from_target: ee, eps_ref: 0.0 }, true);
    assert!(io.observation().iter().all(|x| x.abs() < 1e-6), "{:?}", io.observation());

    // The default history of a contract with the term holds o_t only: not the command terms.
    let mut config = Contract::seed_default(&robot).unwrap().config;
    config.observation.push(ObsTerm { name: ObsKind::EeTargetError, dim: None, scale: 1.0, clip: f64::INFINITY });
    let contract = Contract::resolve(config, &robot).unwrap();
    assert!(!contract.history_terms.iter().any(|k| k.uses_command()), "{:?}", contract.history_terms);
    assert_eq!(contract.obs_dim, 93 + 6);
}

#[test]
fn a_target_beyond_the_command_horizon_is_observed_on_its_bearing_at_the_horizon() {
    let robot = Robot::wqm().unwrap();
    let model = &robot.model;
    let mut config = Contract::seed_default(&robot).unwrap().config;
    config.observation = [ObsKind::Command, ObsKind::EeTargetError]
        .into_iter()
        .map(|name| ObsTerm { name, dim: None, scale: 1.0, clip: f64::INFINITY })
        .collect();
    config.history_length = 0;
    let unlimited = Contract::resolve(config.clone(), &robot).unwrap();
    config.command_horizon_m = Some(1.5);
    let limited = Contract::resolve(config.clone(), &robot).unwrap();

    // Base at (1, 2, 0.5) yawed by +90 degrees: world x is base -y, world y is base +x.
    let q = yawed_stand(&robot);
    let v = DVector::zeros(model.nv());
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &[true; 4] };
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q).unwrap();
    update_frame_placements(model, &mut data);
    let ee = data.o_m_f[robot.ids.ee_frame];
    let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4).into_inner();
    let observe = |contract: &Contract, target: Vector3<f64>| {
        let mut io = PolicyIo::new(&robot, contract.clone());
        io.assemble(&m, &EeCommand { world_from_target: SE3::new(turn, target), eps_ref: 1.0 }, true);
        io.observation().to_vec()
    };
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);

    // 3 m along world x and 4 m along world y (5 m away), 0.8 m high: seen at 1.5 m on the
    // same bearing, at its own height, with its own orientation.
    let far = Vector3::new(4.0, 6.0, 0.8);
    let o = observe(&limited, far);
    let seen = Vector3::new(1.0 + 0.9, 2.0 + 1.2, 0.8);
    let expected_pos = [1.2, -0.9, 0.3];
    for k in 0..3 {
        assert!((o[9 + k] as f64 - expected_pos[k]).abs() < 1e-6, "command position [{k}] = {}, expected {}", o[9 + k], expected_pos[k]);
    }
    let o_free = observe(&unlimited, far);
    assert!(close(&o[..9], &o_free[..9]), "the orientation is the target's own");
    assert!((o_free[9] - 4.0).abs() < 1e-6 && (o_free[10] + 3.0).abs() < 1e-6, "without a horizon: {:?}", &o_free[9..12]);
    // The target error term sees the same point, from the EE.
    let base_rt = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).into_inner().transpose();
    let err = base_rt * (seen - ee.translation);
    for k in 0..3 {
        assert!((o[12 + k] as f64 - err[k]).abs() < 1e-5, "target error [{k}] = {}, expected {}", o[12 + k], err[k]);
    }
    assert!(close(&o[15..18], &o_free[15..18]), "the rotation error is the target's own");

    // Within the horizon nothing changes, to the bit.
    let near = Vector3::new(1.3, 3.1, 0.9);
    assert_eq!(observe(&limited, near), observe(&unlimited, near));
    assert_eq!(within_horizon(&near, &Vector3::new(1.0, 2.0, 0.5), Some(1.5)), near);
    assert_eq!(within_horizon(&far, &Vector3::new(1.0, 2.0, 0.5), None), far);

    // A horizon that is not a positive distance is refused by name.
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        config.command_horizon_m = Some(bad);
        let err = Contract::resolve(config.clone(), &robot).unwrap_err().to_string();
        assert!(err.contains("command_horizon_m") && err.contains("positive distance"), "{err}");
    }
    // It is read from the deploy file, and from an ONNX's metadata entries; absent, it is none.
    let text = reversed_toml(&robot).replace("decimation = 4", "decimation = 4\ncommand_horizon_m = 2.0");
    assert_eq!(Contract::from_toml(&text, "deploy.toml", &robot).unwrap().config.command_horizon_m, Some(2.0));
    assert_eq!(Contract::from_toml(&reversed_toml(&robot), "deploy.toml", &robot).unwrap().config.command_horizon_m, None);
    let mut metadata = std::collections::BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("decimation") || l.starts_with("joint_names") || l.starts_with("default_joint_pos") || l.starts_with("kp") || l.starts_with("kd") || l.starts_with("command_horizon_m")) {
        let (k, v) = line.split_once(" = ").unwrap();
        metadata.insert(k.to_string(), v.to_string());
    }
    metadata.insert("action_scale".to_string(), "{ leg = 0.25, arm = 0.5, wheel = 10.0 }".to_string());
    metadata.insert("observation".to_string(), "[{ name = \"command\" }]".to_string());
    let from_metadata = Contract::from_metadata(&metadata, &robot).unwrap().unwrap();
    assert_eq!(from_metadata.config.command_horizon_m, Some(2.0));
}
