//! Setup shared by the training crate's integration tests.

use wqm_models::Robot;
use wqm_policy::Contract;
use wqm_train::env::{EnvSettings, Task};
use wqm_train::imitate::{Expert, ExpertKind};
use wqm_train::Env;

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
