//! The embedded wqm robot is the one ROBOT_FACTS describes, and its description TOML is checked.

use wqm_models::*;

#[test]
fn wqm_has_22_actuated_joints_in_three_groups() {
    let robot = Robot::wqm().unwrap();
    let m = &robot.model;
    assert_eq!(m.joints().len(), 22);
    assert_eq!((m.nq(), m.nv()), (29, 28));
    assert_eq!((robot.ids.leg.len(), robot.ids.wheel.len(), robot.ids.arm.len()), (12, 4, 6));
    assert_eq!(robot.ids.non_wheel.len(), 18);
    for &w in &robot.ids.wheel {
        assert_eq!(m.joints()[w].kind, JointKind::Continuous);
        assert_eq!(m.joints()[w].limits.effort, 40.0);
    }
}

#[test]
fn wqm_mass_is_the_sum_of_the_published_link_masses() {
    let robot = Robot::wqm().unwrap();
    let legs = 4.0 * (1.543 + 2.997 + 1.405 + 0.995);
    let arm = 0.6735 + 0.607 + 0.918 + 0.70 + 0.359 + 0.403 + 0.11 + 0.6;
    assert!((robot.model.total_mass() - (23.787 + legs + arm)).abs() < 1e-9);
    // Base without arm: about 51.5 kg (ROBOT_FACTS).
    assert!((23.787 + legs - 51.5).abs() < 0.1);
}

#[test]
fn wqm_limits_are_the_published_ones() {
    let robot = Robot::wqm().unwrap();
    let m = &robot.model;
    for leg in ["LF", "LH", "RF", "RH"] {
        let haa = m.joint(&format!("{leg}_HAA")).unwrap().limits;
        let hfe = m.joint(&format!("{leg}_HFE")).unwrap().limits;
        let kfe = m.joint(&format!("{leg}_KFE")).unwrap().limits;
        assert_eq!((haa.lower, haa.upper, haa.effort, haa.velocity), (-0.87, 0.87, 80.0, 20.0));
        assert_eq!((hfe.lower, hfe.upper), (-2.27, 1.22));
        assert_eq!((kfe.lower, kfe.upper), (0.0, 2.094));
        assert_eq!(m.joint(&format!("{leg}_KFE")).unwrap().damping, 0.05);
    }
    let efforts: Vec<f64> = robot.ids.arm.iter().map(|&j| m.joints()[j].limits.effort).collect();
    assert_eq!(efforts, vec![24.0, 24.0, 24.0, 8.0, 8.0, 8.0]);
}

#[test]
fn stand_puts_all_four_wheels_on_the_ground_with_the_base_about_051_m_high() {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    assert!((q[2] - 0.51).abs() < 0.01, "stand base height {}", q[2]);
    let mut data = Data::new(&robot.model);
    forward_kinematics(&robot.model, &mut data, &q).unwrap();
    update_frame_placements(&robot.model, &mut data);
    for &f in &robot.ids.wheel_centers {
        let z = data.o_m_f[f].translation.z;
        assert!((z - robot.spec.wheel_radius_m).abs() < 1e-9, "wheel centre at {z}");
    }
    // The IMU sits on the trunk, the EE in front of it and above the trunk.
    let ee = data.o_m_f[robot.ids.ee_frame].translation;
    assert!(ee.x > 0.3 && ee.z > q[2] + 0.079, "EE at {ee:?}");
}

#[test]
fn arm_span_is_shoulder_to_flange_at_full_reach() {
    let robot = Robot::wqm().unwrap();
    let m = &robot.model;
    let j3 = m.bodies()[m.joint("arm_j3").unwrap().body].placement.translation.norm();
    let j4 = m.bodies()[m.joint("arm_j4").unwrap().body].placement.translation.norm();
    let flange = m.frames()[m.frame_id("flange").unwrap()].placement.translation.norm();
    assert!((j3 + j4 + flange - robot.spec.arm_span_m).abs() < 0.01);
}

#[test]
fn misspelled_keys_and_incomplete_poses_in_the_description_fail_loudly() {
    let misspelled = WQM_TOML.replace("wheel_radius_m", "wheel_radius");
    let err = Robot::from_strs(WQM_URDF, &misspelled, "test.toml").unwrap_err().to_string();
    assert!(err.contains("test.toml") && err.contains("wheel_radius"), "{err}");

    let incomplete = WQM_TOML.replacen("LF_HAA = 0.0\n", "", 1);
    let err = Robot::from_strs(WQM_URDF, &incomplete, "test.toml").unwrap_err().to_string();
    assert!(err.contains("LF_HAA"), "{err}");

    let unknown = WQM_TOML.replace("\"arm_j6\"]", "\"arm_j7\"]");
    let err = Robot::from_strs(WQM_URDF, &unknown, "test.toml").unwrap_err().to_string();
    assert!(err.contains("arm_j7") && err.contains("arm_j6"), "{err}");

    let out_of_limits = WQM_TOML.replacen("LF_KFE = 0.6", "LF_KFE = -0.6", 1);
    let err = Robot::from_strs(WQM_URDF, &out_of_limits, "test.toml").unwrap_err().to_string();
    assert!(err.contains("outside the joint limits"), "{err}");

    let err = Robot::wqm().unwrap().pose_q("sit").unwrap_err().to_string();
    assert!(err.contains("stand") && err.contains("stow"), "{err}");
}

#[test]
fn every_body_inertia_is_physical() {
    let robot = Robot::wqm().unwrap();
    for b in robot.model.bodies() {
        let eig = b.inertia.inertia_com.symmetric_eigenvalues();
        assert!(b.inertia.mass > 0.0, "{}", b.name);
        assert!(eig.min() > 0.0, "{}: {eig:?}", b.name);
        let (x, y, z) = (eig[0], eig[1], eig[2]);
        assert!(x + y >= z && y + z >= x && x + z >= y, "{}: {eig:?}", b.name);
    }
}

#[test]
fn ik_forward_kinematics_of_k_matches_ours() {
    let robot = Robot::wqm().unwrap();
    let ik = ArmIk::new(&robot).unwrap();
    let m = &robot.model;
    let mut data = Data::new(m);
    let mut q = robot.pose_q("stand").unwrap();
    // Any base pose: the IK works in the base frame.
    q[0] = 0.3;
    q[3] = 0.1;
    q[6] = (1.0f64 - 0.01).sqrt();
    for s in 0..10 {
        let arm: Vec<f64> = robot
            .ids
            .arm
            .iter()
            .enumerate()
            .map(|(i, &j)| {
                let l = m.joints()[j].limits;
                let t = ((s * 7 + i * 3) % 10) as f64 / 10.0;
                l.lower + t * (l.upper - l.lower)
            })
            .collect();
        for (&j, x) in robot.ids.arm.iter().zip(&arm) {
            q[m.joints()[j].idx_q] = *x;
        }
        forward_kinematics(m, &mut data, &q).unwrap();
        update_frame_placements(m, &mut data);
        let ours = data.o_m_f[robot.ids.base_frame].inverse().compose(&data.o_m_f[robot.ids.ee_frame]);
        let theirs = ik.forward(&arm).unwrap();
        assert!((ours.translation - theirs.translation).norm() < 1e-12);
        assert!((ours.rotation - theirs.rotation).norm() < 1e-12);
    }
}

#[test]
fn ik_reaches_reachable_poses_within_limits_and_refuses_unreachable_ones() {
    let robot = Robot::wqm().unwrap();
    let ik = ArmIk::new(&robot).unwrap();
    let m = &robot.model;
    let stand = robot.pose_q("stand").unwrap();
    let seed: Vec<f64> = robot.ids.arm.iter().map(|&j| stand[m.joints()[j].idx_q]).collect();
    let targets = [
        vec![0.3, -1.2, 1.0, 0.5, 0.4, -0.3],
        vec![-0.8, -0.6, 2.0, -1.0, 1.0, 1.5],
        vec![1.2, -1.8, 1.5, 0.0, -1.2, 0.0],
        vec![-2.0, -1.0, 0.8, 2.0, 0.3, -2.0],
    ];
    for arm in &targets {
        let target = ik.forward(arm).unwrap();
        let solution = ik.solve(&target, &seed).unwrap_or_else(|e| panic!("{arm:?}: {e}"));
        let reached = ik.forward(&solution).unwrap();
        assert!((reached.translation - target.translation).norm() < 1e-4);
        assert!(spatial::log3(&(reached.rotation.transpose() * target.rotation)).norm() < 1e-3);
        for (&j, x) in robot.ids.arm.iter().zip(&solution) {
            let l = m.joints()[j].limits;
            assert!(*x >= l.lower - 1e-12 && *x <= l.upper + 1e-12);
        }
    }
    let far = SE3::new(nalgebra::Matrix3::identity(), nalgebra::Vector3::new(2.0, 0.0, 0.5));
    assert!(matches!(ik.solve(&far, &seed), Err(ModelError::IkNotConverged { .. })));
    assert!(matches!(ik.solve(&far, &[0.0; 3]), Err(ModelError::Dimension { .. })));
}
