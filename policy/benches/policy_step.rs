//! Inference of the seed-sized student actor (125-512-256-128-22, Elu) at batch 1 with tract.
//! Run: `cargo bench -p wqm-policy --bench policy_step`; `tools/bench_onnx.py` puts the median
//! next to onnxruntime's on the same file.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use wqm_policy::Network;

fn benches(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/seed_actor.onnx");
    let mut net = Network::load(path).expect("fixture");
    let obs: Vec<f32> = (0..125).map(|i| ((i as f32) * 0.37).sin()).collect();
    c.bench_function("seed_actor_inference", |b| b.iter(|| black_box(net.run(&[&obs]).expect("run")[0][0])));
}

criterion_group!(policy_step, benches);
criterion_main!(policy_step);
