//! The comparison's inner loop: one short trial per controller through `run_trial` (simulator,
//! controller, checks, metrics and the steps.csv row), and the simulator's readout that the
//! runner takes every physics step for the seed's failure conditions. Run:
//! `cargo bench -p wqm-compare --bench trial`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use wqm_compare::runner::{run_trial, stand_placements, ControllerSpec, RunOptions};
use wqm_compare::scenario::Scenario;
use wqm_models::Robot;

fn benches(c: &mut Criterion) {
    let robot = Robot::wqm().expect("robot");
    let text = Scenario::builtin_text("fixed_points")
        .expect("embedded")
        .replace("duration_s = 6.0", "duration_s = 0.5")
        .replace("hold_window_s = 2.0", "hold_window_s = 0.25");
    let scenario = Scenario::from_toml(&text, "bench").expect("scenario");
    let (base, ee, _) = stand_placements(&robot).expect("stand");
    let trial = scenario.realise(&robot, &base, &ee, 0, 0).expect("trial");
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/../policy/tests/fixtures");
    let policy = format!("policy:{fixtures}/seed_student.onnx@{fixtures}/seed_student.toml");
    let opts = RunOptions::default();
    let mut g = c.benchmark_group("trial_0.5s");
    g.sample_size(10);
    for spec in ["wqp", "hqp", policy.as_str()] {
        let spec = ControllerSpec::parse(spec).expect("spec");
        g.bench_function(spec.name(), |b| {
            b.iter(|| black_box(run_trial(&robot, &scenario, &trial, &spec, &opts).expect("trial").row.summary.steps))
        });
    }
    g.finish();

    let mut sim = wqm_sim::Sim::new(&robot, wqm_sim::SimSettings::default(), wqm_sim::Terrain::Flat).expect("sim");
    sim.set_state(&robot.pose_q("stand").expect("stand"), &nalgebra::DVector::zeros(robot.model.nv())).expect("state");
    c.bench_function("sim_readout", |b| b.iter(|| black_box(sim.readout().failure)));
}

criterion_group!(group, benches);
criterion_main!(group);
