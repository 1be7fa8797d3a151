//! Prints the state of a 3 s run from a moving start with the wheels driven (four contacts) at
//! four steps, to compare two builds of the simulator to round-off (see
//! `vendor/rapier3d-f64/WQM_PATCH.md`). Run: `cargo run --release -p wqm-sim --example
//! trajectory_dump`.

use wqm_models::Robot;
use wqm_sim::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let robot = Robot::wqm()?;
    let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat)?;
    let mut q = robot.pose_q("stand")?;
    q[2] += 0.05;
    let v = nalgebra::DVector::from_fn(robot.model.nv(), |i, _| 0.3 * (i as f64 * 1.7).sin());
    sim.set_state(&q, &v)?;
    let mut hold = PoseHold::new(&robot, "stand")?;
    hold.set_wheel_velocity(&robot, &[2.0, 1.0, 2.0, 1.0]);
    let mut tau = vec![0.0; 22];
    for k in 0..1500 {
        let (q, v) = sim.state();
        hold.torques(sim.model(), &q, &v, &mut tau);
        sim.step(&tau)?;
        if [0, 9, 99, 1499].contains(&k) {
            let (q, v) = sim.state();
            println!("step {k}: q {:?}", q.as_slice());
            println!("step {k}: v {:?}", v.as_slice());
        }
    }
    Ok(())
}
