//! Setup shared by the training crate's integration tests.

use wqm_models::Robot;
use wqm_policy::Contract;
use wqm_train::env::{EnvSettings, Task};
use wqm_train::imitate::{Expert, ExpertKind, ImitationSettings};
use wqm_train::learner::NetworkSettings;
use wqm_train::{Env, TrainSettings};

/// The plain actor's contract, a nominal reach environment (seed 5) and a WQP expert, after five
/// policy steps acted by the expert: the joints are off their defaults and move, the wheels turn.
pub fn moving_env(robot: &Robot) -> (Contract, Env, Expert) {
    let contract = wqm_train::actor_contract(robot).unwrap();
    let mut env = Env::new(robot, contract.clone(), EnvSettings::nominal(Task::Reach), 5).unwrap();
    let mut expert = Expert::new(robot, ExpertKind::Wqp, wqm_wbc::WbcSettings::default(), false).unwrap();
    expert.reset(&env);
    let mut label = vec![0.0f32; contract.joint_map.len()];
    for _ in 0..5 {
        expert.label(&env, &contract, 0.02, &mut label);
        env.step(&label).unwrap();
    }
    (contract, env, expert)
}

/// A small imitation run: 4 environments, 0.6 s reach episodes, the bundled policy's PD (softer
/// damping, see models/policies/README.md), a 64-64 actor, 8 DAgger rounds of 15 steps, no PPO.
pub fn small_imitation(seed: u64) -> TrainSettings {
    let mut env = EnvSettings::nominal(Task::Reach);
    env.episode_s = 0.6;
    TrainSettings {
        seed,
        envs: 4,
        iterations: 0,
        kp_scale: 0.5,
        kd_scale: 0.1,
        env,
        network: NetworkSettings { actor_hidden: vec![64, 64], critic_hidden: vec![32], latent_dim: 0, ..NetworkSettings::default() },
        imitation: ImitationSettings { rounds: 8, steps_per_env: 15, beta_rounds: 4, updates_per_round: 100, minibatch: 128, ..ImitationSettings::default() },
        ..TrainSettings::default()
    }
}
