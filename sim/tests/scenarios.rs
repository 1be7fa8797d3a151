//! Terrain, disturbances and the seed's failure conditions as the simulator reports them.

use nalgebra::DVector;
use wqm_models::*;
use wqm_sim::*;

fn hold(sim: &mut Sim, robot: &Robot, seconds: f64) {
    drive(sim, robot, PoseHold::new(robot, "stand").unwrap(), seconds);
}

fn drive(sim: &mut Sim, robot: &Robot, mut ctrl: PoseHold, seconds: f64) {
    let mut tau = vec![0.0; robot.model.joints().len()];
    for _ in 0..(seconds / sim.settings().dt_s) as usize {
        let (q, v) = sim.state();
        ctrl.torques(&robot.model, &q, &v, &mut tau);
        sim.step(&tau).unwrap();
    }
}

#[test]
fn the_robot_stands_on_rough_terrain() {
    let robot = Robot::wqm().unwrap();
    let terrain = Terrain::Rough { amplitude_m: 0.03, seed: 11, size_m: 10.0, resolution_m: 0.1 };
    let mut sim = Sim::new(&robot, SimSettings::default(), terrain).unwrap();
    hold(&mut sim, &robot, 2.0);
    let r = sim.readout();
    assert!(r.failure.is_none(), "{:?}", r.failure);
    assert!(r.wheel_contact.iter().all(|c| *c));
}

#[test]
fn rough_terrain_is_reproducible_per_seed_and_differs_between_seeds() {
    let grid = |seed| Terrain::Rough { amplitude_m: 0.03, seed, size_m: 4.0, resolution_m: 0.1 }.grid().unwrap().2;
    assert_eq!(grid(1), grid(1));
    assert_ne!(grid(1), grid(2));
    let h = grid(1);
    let peak = h.iter().cloned().fold(0.0, |a: f64, b| a.max(b.abs()));
    assert!(peak > 0.005 && peak <= 0.03 + 1e-12, "peak {peak}");
}

#[test]
fn a_hard_push_tips_the_robot_and_the_failure_is_reported() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    sim.add_push(Push { start_s: 0.2, duration_s: 0.3, force_n: [0.0, 2000.0, 0.0], torque_nm: [600.0, 0.0, 0.0] });
    hold(&mut sim, &robot, 0.1);
    assert!(sim.readout().failure.is_none());
    hold(&mut sim, &robot, 1.9);
    let r = sim.readout();
    assert!(r.failure.is_some(), "a 2 kN side push for 0.3 s left the robot standing");
}

#[test]
fn a_base_on_the_ground_is_too_low_and_in_collision() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    let mut q = robot.pose_q("stand").unwrap();
    q[2] = 0.07; // trunk box half height 0.079: the box rests on the ground
    sim.set_state(&q, &DVector::zeros(robot.model.nv())).unwrap();
    sim.step(&[0.0; 22]).unwrap();
    let r = sim.readout();
    assert_eq!(r.failure, Some(Failure::BaseTooLow));
    assert!(r.base_collision);
    // Upside down: tipped, whatever the height.
    let mut q = robot.pose_q("stand").unwrap();
    q[2] = 2.0;
    q[3] = 1.0;
    q[6] = 0.0;
    sim.set_state(&q, &DVector::zeros(robot.model.nv())).unwrap();
    assert_eq!(sim.readout().failure, Some(Failure::Tipped));
}

#[test]
fn a_payload_at_the_ee_adds_its_weight_to_the_wheel_loads() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    sim.set_payload(2.0).unwrap();
    hold(&mut sim, &robot, 1.5);
    let fz: f64 = sim.readout().wheel_normal_force_n.iter().map(|f| f.z).sum();
    let weight = sim.total_mass() * 9.81;
    assert!((fz - weight).abs() < 0.02 * weight, "{fz} vs {weight}");
    assert!(sim.set_payload(-1.0).is_err());
}

#[test]
fn a_trunk_mass_offset_adds_its_weight_to_the_wheel_loads() {
    let robot = Robot::wqm().unwrap();
    for delta in [3.0, -2.0] {
        let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
        sim.set_trunk_mass_offset(delta).unwrap();
        hold(&mut sim, &robot, 1.5);
        let fz: f64 = sim.readout().wheel_normal_force_n.iter().map(|f| f.z).sum();
        let weight = sim.total_mass() * 9.81;
        assert!((sim.total_mass() - robot.model.total_mass() - delta).abs() < 1e-12);
        assert!((fz - weight).abs() < 0.02 * weight, "{delta} kg: {fz} vs {weight}");
    }
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    assert!(sim.set_trunk_mass_offset(-1e3).is_err());
    assert!(sim.set_trunk_mass_offset(f64::NAN).is_err());
}

#[test]
fn bad_torques_are_refused_without_stepping() {
    let robot = Robot::wqm().unwrap();
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    let before = sim.state();
    let mut tau = vec![0.0; 22];
    tau[5] = f64::NAN;
    assert!(matches!(sim.step(&tau), Err(SimError::NotFinite { index: 5, .. })));
    assert!(matches!(sim.step(&[0.0; 3]), Err(SimError::Dimension { expected: 22, .. })));
    assert_eq!(sim.state(), before);
    assert_eq!(sim.time_s(), 0.0);
    // Out-of-limit torques are clipped to the URDF effort limits.
    sim.step(&[1e6; 22]).unwrap();
    let r = sim.readout();
    for (t, j) in r.tau_nm.iter().zip(robot.model.joints()) {
        assert_eq!(*t, j.limits.effort);
    }
}

#[test]
fn settings_are_validated_and_unknown_keys_refused() {
    let robot = Robot::wqm().unwrap();
    let bad = SimSettings { dt_s: 0.0, ..SimSettings::default() };
    assert!(matches!(Sim::new(&robot, bad, Terrain::Flat), Err(SimError::Settings(_))));
    let parsed: std::result::Result<SimSettings, _> = toml::from_str("dt_s = 0.001\nsolver_iters = 3\n");
    assert!(parsed.unwrap_err().to_string().contains("solver_iters"));
    let parsed: SimSettings = toml::from_str("dt_s = 0.001\n").unwrap();
    assert_eq!(parsed.dt_s, 0.001);
    assert_eq!(parsed.solver_iterations, SimSettings::default().solver_iterations);
}

#[test]
fn height_fields_are_where_the_terrain_says_in_world_coordinates() {
    let robot = Robot::wqm().unwrap();
    let terrains = [
        Terrain::Rough { amplitude_m: 0.05, seed: 5, size_m: 6.0, resolution_m: 0.25 },
        Terrain::Slope { angle_rad: 0.2, size_m: 10.0 },
        Terrain::Steps { height_m: 0.05, length_m: 0.3, size_m: 10.0 },
    ];
    for terrain in terrains {
        let mut sim = Sim::new(&robot, SimSettings::default(), terrain.clone()).unwrap();
        sim.step(&[0.0; 22]).unwrap(); // builds the broad phase
        let (n, size, h) = terrain.grid().unwrap();
        let coord = |i: usize| -size / 2.0 + size * i as f64 / (n - 1) as f64;
        // Grid nodes, away from the border: exact heights, and the x/y orientation is checked
        // because rough terrain is not symmetric.
        for (i, j) in [(n / 2 + 3, n / 2 - 5), (n / 4, 3 * n / 4), (3 * n / 4, n / 5), (n - 3, 2)] {
            let (x, y) = (coord(i), coord(j));
            let got = sim.ground_height_at(x, y).unwrap();
            assert!((got - h[i * n + j]).abs() < 1e-6, "{terrain:?} at ({x}, {y}): {got} vs {}", h[i * n + j]);
        }
        // Between nodes along x on the slope: the analytic height.
        if let Terrain::Slope { angle_rad, .. } = terrain {
            let got = sim.ground_height_at(3.013, 0.37).unwrap();
            assert!((got - (3.013 - 1.0) * angle_rad.tan()).abs() < 1e-6);
        }
    }
}

#[test]
fn an_ee_touching_the_ground_is_reported_as_an_ee_collision() {
    let robot = Robot::wqm().unwrap();
    let model = &robot.model;
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
    // Nose down by 90 degrees (rotation about y), the arm raised in front now points down; place
    // the base so that the EE frame sits 2 cm into the ground.
    let mut q = robot.pose_q("stand").unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    q[3] = 0.0;
    q[4] = h;
    q[5] = 0.0;
    q[6] = h;
    q[2] = 0.0;
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q).unwrap();
    update_frame_placements(model, &mut data);
    q[2] = -data.o_m_f[robot.ids.ee_frame].translation.z - 0.02;
    sim.set_state(&q, &DVector::zeros(model.nv())).unwrap();
    sim.step(&[0.0; 22]).unwrap();
    let r = sim.readout();
    assert!(r.ee_collision, "EE at {:?}", r.world_from_ee.translation);
    assert!(r.failure.is_some());
}

#[test]
fn lowering_the_ground_friction_makes_the_driven_wheels_slip() {
    let robot = Robot::wqm().unwrap();
    let speed = |friction: f64| {
        let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
        hold(&mut sim, &robot, 0.2);
        sim.set_ground_friction(friction).unwrap();
        let mut pd = JointPd::from_robot(&robot).unwrap();
        for &w in &robot.ids.wheel {
            pd.kd[w] = 4.0;
        }
        let mut ctrl = PoseHold::with_pd(&robot, "stand", pd).unwrap();
        ctrl.set_wheel_velocity(&robot, &[8.0; 4]);
        let x0 = sim.state().0[0];
        drive(&mut sim, &robot, ctrl, 1.0);
        sim.state().0[0] - x0
    };
    let grippy = speed(1.0);
    let icy = speed(0.05);
    println!("1 s of wheel drive: {grippy:.3} m on the nominal ground, {icy:.3} m on ice");
    assert!(icy < 0.5 * grippy, "{icy} vs {grippy}");
    assert!(Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap().set_ground_friction(-1.0).is_err());
}
