//! The trainer's hot paths: one policy step of one environment (10 physics steps, readout,
//! RFM reward, observation), the same for 16 environments in parallel, the actor-critic's
//! rollout inference for 64 environments, and one PPO update (one epoch of four minibatches
//! of 384 samples) with the default networks (256-128-64, ELU); for the imitation warm start,
//! the WQP expert's label of one state, the arm's IK labels of one state and one
//! behaviour-cloning Adam step (512 samples, the bundled policy's 512-256-128 actor).
//! Run: `cargo bench -p wqm-train --bench train_step`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use std::hint::black_box;
use wqm_models::Robot;
use wqm_train::env::{EnvSettings, VecEnv};
use wqm_train::learner::{ActorCritic, Dims, Learner, NetworkSettings, Rollout};
use wqm_train::imitate::{ArmIkLabels, Expert, ExpertKind, WheelStanceLabels};
use wqm_train::{actor_contract, Env, PpoSettings, PRIVILEGED_DIM};

fn benches(c: &mut Criterion) {
    let robot = Robot::wqm().expect("robot");
    let contract = actor_contract(&robot).expect("contract");
    let settings = EnvSettings::default();
    let action = vec![0.0f32; 22];
    let mut env = Env::new(&robot, contract.clone(), settings.clone(), 1).expect("env");
    let mut g = c.benchmark_group("train");
    g.sample_size(20);
    g.bench_function("env_policy_step", |b| b.iter(|| black_box(env.step(&action).expect("step").reward)));
    let mut envs = VecEnv::new(&robot, &contract, &settings, 16, 1).expect("envs");
    let actions = vec![0.0f32; 16 * 22];
    g.bench_function("vec_env_16_policy_step", |b| b.iter(|| black_box(envs.step(&actions).expect("step").len())));

    let dims = Dims { obs: 93, critic: 93 + PRIVILEGED_DIM, act: 22, privileged: PRIVILEGED_DIM, history: 0, latent: 0 };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let model = ActorCritic::new(&NetworkSettings { latent_dim: 0, ..NetworkSettings::default() }, dims, &mut rng, &Default::default());
    let ppo = PpoSettings { epochs: 1, minibatches: 4, ..PpoSettings::default() };
    let mut learner = Learner::new(model, ppo, dims);
    let n = 64;
    let obs: Vec<f32> = (0..n * 93).map(|i| ((i as f32) * 0.37).sin()).collect();
    let cobs: Vec<f32> = (0..n * dims.critic).map(|i| ((i as f32) * 0.11).cos()).collect();
    g.bench_function("actor_critic_inference_64", |b| b.iter(|| black_box(learner.act(&obs, &cobs, &[], &[], n).0[0])));
    let samples = 64 * 24;
    let rollout = Rollout {
        obs: (0..samples * 93).map(|i| ((i as f32) * 0.37).sin()).collect(),
        critic_obs: (0..samples * dims.critic).map(|i| ((i as f32) * 0.11).cos()).collect(),
        actions: (0..samples * 22).map(|i| ((i as f32) * 0.23).sin()).collect(),
        log_probs: vec![-30.0; samples],
        mu: vec![0.0; samples * 22],
        std: vec![1.0; 22],
        values: vec![0.0; samples],
        advantages: (0..samples).map(|i| ((i as f32) * 0.7).sin()).collect(),
        returns: (0..samples).map(|i| ((i as f32) * 0.3).cos()).collect(),
        ..Rollout::default()
    };
    g.bench_function("ppo_update_1536_samples_4_minibatches", |b| b.iter(|| black_box(learner.update(&rollout, &mut rng).surrogate)));

    // Imitation: the expert labels the state a policy step reached (the WQP solve dominates).
    let mut expert = Expert::new(&robot, ExpertKind::Wqp, wqm_wbc::WbcSettings::default(), true).expect("expert");
    let mut env = Env::new(&robot, contract.clone(), EnvSettings::nominal(wqm_train::Task::Reach), 2).expect("env");
    expert.reset(&env);
    let mut label = vec![0.0f32; 22];
    g.bench_function("expert_label_wqp", |b| b.iter(|| black_box(expert.label(&env, &contract, 0.02, &mut label))));
    // The arm's IK labels on top (`arm_labels = "ik"`): kinematics, Jacobian, a 6 x 6 solve, gravity.
    let mut ik = ArmIkLabels::new(&robot, &contract, &wqm_wbc::WbcSettings::default(), 0.3, None).expect("ik labels");
    let q = env.with_measurement(|m, _| m.q.clone());
    let target = env.target();
    g.bench_function("arm_ik_labels", |b| b.iter(|| black_box(ik.blend(&robot, &contract, &q, &target, 0.1, &mut label))));
    // The wheels' stance labels (`wheel_labels = "stance"`): kinematics and four axle products.
    let mut ws = WheelStanceLabels::new(&robot, &contract, 1.0, 0.5).expect("stance labels");
    let qdot = env.with_measurement(|m, _| m.v.clone());
    let contact = [true; 4];
    let m = wqm_models::Measurement { t_s: 0.0, q: &q, v: &qdot, wheel_contact: &contact };
    g.bench_function("wheel_stance_labels", |b| b.iter(|| black_box(ws.blend(&robot, &contract, &m, &target, 0.1, &mut label))));
    env.step(&label).expect("step");
    let model = ActorCritic::new(&NetworkSettings { latent_dim: 0, actor_hidden: vec![512, 256, 128], ..NetworkSettings::default() }, dims, &mut rng, &Default::default());
    let mut learner = Learner::new(model, PpoSettings::default(), dims);
    let b = 512;
    let labels: Vec<f32> = (0..b * 22).map(|i| ((i as f32) * 0.13).sin()).collect();
    let obs512: Vec<f32> = (0..b * 93).map(|i| ((i as f32) * 0.37).sin()).collect();
    let weights = wqm_train::imitate::torque_weights(&contract);
    g.bench_function("bc_step_512_samples", |bch| bch.iter(|| black_box(learner.imitate(&obs512, &labels, &weights, b, 1e-3))));
    g.finish();
}

criterion_group!(train, benches);
criterion_main!(train);
