//! Runs the controller on the stand state and prints iterations and solve times, for tuning.
use nalgebra::DVector;
use wqm_models::{Controller, EeCommand, Measurement, Robot};
use wqm_wbc::{Mode, WbcController, WbcSettings};

fn main() {
    let robot = Robot::wqm().expect("robot");
    let q = robot.pose_q("stand").expect("stand");
    let v = DVector::zeros(robot.model.nv());
    let contact = [true; 4];
    let mut data = wqm_models::Data::new(&robot.model);
    wqm_models::forward_kinematics(&robot.model, &mut data, &q).expect("fk");
    wqm_models::update_frame_placements(&robot.model, &mut data);
    let mut target = data.o_m_f[robot.ids.ee_frame];
    target.translation.x += 0.05;
    let command = EeCommand { world_from_target: target, eps_ref: 0.1 };
    let tol: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1e-8);
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let mut s = WbcSettings::default();
        s.solver.tolerance = tol;
        let mut c = WbcController::new(&robot, mode, s).expect("controller");
        let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
        c.reset(&m);
        let mut tau = vec![0.0; 22];
        let mut times = Vec::new();
        for k in 0..200 {
            let m = Measurement { t_s: k as f64 * 0.002, q: &q, v: &v, wheel_contact: &contact };
            let st = c.control(&m, &command, &mut tau);
            times.push((c.status().tick_time_s, c.status().solve_time_s, c.status().iterations));
            if k == 0 {
                println!("{mode:?}: {st:?} {:?}", c.status());
            }
        }
        times.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mid = times[times.len() / 2];
        println!("{mode:?}: tick median {:.0} us, solve {:.0} us, iterations {}", mid.0 * 1e6, mid.1 * 1e6, mid.2);
    }
}
