//! Open-loop skid-steering probe: legs held in the stand pose, left and right wheels at
//! opposite speeds; prints the trunk's yaw rate. `cargo run --release -p wqm-sim --example skid_probe`
use wqm_models::Robot;
use wqm_sim::{JointPd, PoseHold, Sim, SimSettings, Terrain};

fn main() {
    let robot = Robot::wqm().unwrap();
    let q0 = robot.pose_q("stand").unwrap();
    // Wheel side from the stand pose's wheel-joint body placement.
    let mut data = wqm_models::Data::new(&robot.model);
    wqm_models::forward_kinematics(&robot.model, &mut data, &q0).unwrap();
    let sides: Vec<f64> = robot.ids.wheel.iter().map(|&w| {
        let b = robot.model.joints()[w].body;
        data.o_m_i[b].translation.y.signum()
    }).collect();
    let axes: Vec<f64> = robot.ids.wheel.iter().map(|&w| {
        let b = robot.model.joints()[w].body;
        let j = &robot.model.joints()[w];
        (data.o_m_i[b].rotation * j.axis).y.signum()
    }).collect();
    println!("sides {sides:?} axis y sign {axes:?}");
    for &rho in &[1.0, 2.0, 4.0, 8.0, 12.0] {
        let mut sim = Sim::new(&robot, SimSettings::default(), Terrain::Flat).unwrap();
        sim.set_state(&q0, &nalgebra::DVector::zeros(robot.model.nv())).unwrap();
        let mut pd = JointPd::from_robot(&robot).unwrap();
        for &w in &robot.ids.wheel { pd.kd[w] = 4.0; }
        let mut hold = PoseHold::with_pd(&robot, "stand", pd).unwrap();
        // Positive yaw: left wheels back, right wheels forward. Hub velocity = r w (a x z);
        // for an axle along +y, a x z = +x.
        let w: Vec<f64> = sides.iter().zip(&axes).map(|(s, a)| -s * a * rho).collect();
        hold.set_wheel_velocity(&robot, &w);
        let mut tau = vec![0.0; robot.model.joints().len()];
        let mut yaw_rates = Vec::new();
        for k in 0..1500 {
            let (q, v) = sim.state();
            hold.torques(&robot.model, &q, &v, &mut tau);
            sim.step(&tau).unwrap();
            if k % 250 == 249 {
                let r = sim.readout();
                yaw_rates.push((r.base_angular_velocity.z, r.q[0], r.q[1], r.failure.is_some()));
            }
        }
        let wt: Vec<f64> = robot.ids.wheel.iter().map(|&j| sim.readout().tau_nm[j]).collect();
        println!("rho {rho}: (yaw rate, x, y, failed) every 0.5 s {yaw_rates:.3?}; wheel torques {wt:.2?}");
    }
}
