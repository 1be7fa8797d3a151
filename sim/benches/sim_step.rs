//! One physics step of the standing wqm robot (four wheel contacts, joint PD at the physics
//! rate), and the same step with the knobs that decide its cost. Run:
//! `cargo bench -p wqm-sim --bench sim_step`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;
use wqm_models::Robot;
use wqm_sim::*;

struct Stand {
    sim: Sim,
    hold: PoseHold,
    tau: Vec<f64>,
    q: nalgebra::DVector<f64>,
    v: nalgebra::DVector<f64>,
}

impl Stand {
    fn new(robot: &Robot, settings: SimSettings, height: f64) -> Self {
        let mut sim = Sim::new(robot, settings, Terrain::Flat).expect("sim");
        let mut start = robot.pose_q("stand").expect("stand");
        start[2] += height;
        sim.set_state(&start, &nalgebra::DVector::zeros(robot.model.nv())).expect("state");
        let hold = PoseHold::new(robot, "stand").expect("gains");
        let (q, v) = sim.state();
        Self { sim, hold, tau: vec![0.0; 22], q, v }
    }

    /// One control-and-physics step; returns the base height so the work cannot be optimised away.
    fn step(&mut self) -> f64 {
        self.sim.state_into(&mut self.q, &mut self.v);
        self.hold.torques(self.sim.model(), &self.q, &self.v, &mut self.tau);
        self.sim.step(&self.tau).expect("step");
        self.q[2]
    }
}

fn benches(c: &mut Criterion) {
    let robot = Robot::wqm().expect("robot");
    let mut stand = Stand::new(&robot, SimSettings::default(), 0.0);
    // Settle on the ground first so that the measured steps all have four contacts.
    for _ in 0..500 {
        stand.step();
    }
    assert!(stand.sim.readout().wheel_contact.iter().all(|c| *c));
    c.bench_function("step_standing", |b| b.iter(|| black_box(stand.step())));

    let mut group = c.benchmark_group("step_standing_solver_iterations");
    for iters in [1usize, 2, 4, 8] {
        let settings = SimSettings { solver_iterations: iters, ..SimSettings::default() };
        let mut s = Stand::new(&robot, settings, 0.0);
        for _ in 0..500 {
            s.step();
        }
        group.bench_with_input(BenchmarkId::from_parameter(iters), &iters, |b, _| b.iter(|| black_box(s.step())));
    }
    group.finish();

    let mut frictionless = Stand::new(&robot, SimSettings { joint_dynamics: false, ..SimSettings::default() }, 0.0);
    for _ in 0..500 {
        frictionless.step();
    }
    c.bench_function("step_standing_without_joint_damping_and_friction", |b| b.iter(|| black_box(frictionless.step())));

    let mut cyl = Stand::new(&robot, SimSettings { wheel_shape: WheelShape::Cylinder, ..SimSettings::default() }, 0.0);
    for _ in 0..500 {
        cyl.step();
    }
    c.bench_function("step_standing_cylinder_wheels", |b| b.iter(|| black_box(cyl.step())));

    // Without contacts: the multibody dynamics alone. Re-placed every 1000 steps so it never lands.
    let mut air = Stand::new(&robot, SimSettings::default(), 50.0);
    let start = robot.pose_q("stand").expect("stand");
    let mut n = 0usize;
    c.bench_function("step_in_the_air", |b| {
        b.iter(|| {
            n += 1;
            if n.is_multiple_of(1000) {
                let mut q = start.clone();
                q[2] += 50.0;
                air.sim.set_state(&q, &nalgebra::DVector::zeros(robot.model.nv())).expect("state");
            }
            black_box(air.step())
        })
    });
}

criterion_group!(sim_step, benches);
criterion_main!(sim_step);
