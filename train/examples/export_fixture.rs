//! Writes the trainer's export fixtures: a small teacher-student run (seed 11, one iteration),
//! its student as `student_actor.onnx` and `student_estimator.onnx`, and the observations and
//! histories of its environments as `student_inputs.json`. `tools/train_onnx_fixtures.py` then
//! adds onnxruntime's outputs (`student_onnxruntime.json`), which `tests/onnxruntime.rs` checks
//! tract against.
//!
//! ```text
//! cargo run -p wqm-train --example export_fixture && python3 tools/train_onnx_fixtures.py
//! ```

use wqm_models::Robot;
use wqm_train::env::{EnvSettings, Task};
use wqm_train::learner::NetworkSettings;
use wqm_train::{TrainSettings, Trainer};

fn main() -> anyhow::Result<()> {
    let robot = Robot::wqm()?;
    let mut env = EnvSettings::nominal(Task::Reach);
    env.episode_s = 1.0;
    let settings = TrainSettings {
        seed: 11,
        envs: 6,
        steps_per_env: 16,
        iterations: 1,
        env,
        network: NetworkSettings { actor_hidden: vec![64, 32], critic_hidden: vec![32], latent_dim: 8, encoder_hidden: vec![16], estimator_hidden: vec![32], init_std: 1.0, residual: false },
        ..TrainSettings::default()
    };
    let mut t = Trainer::new(&robot, settings)?;
    t.iterate()?;
    let e = t.export()?;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join("student_actor.onnx"), &e.actor)?;
    std::fs::write(dir.join("student_estimator.onnx"), e.estimator.as_deref().unwrap_or_default())?;
    let obs: Vec<Vec<f32>> = t.envs().envs().iter().map(|e| e.observation().to_vec()).collect();
    let history: Vec<Vec<f32>> = t.envs().envs().iter().map(|e| e.io().history().to_vec()).collect();
    let trainer_actions: Vec<Vec<f32>> = (0..t.envs().len()).map(|i| t.act_mean(i)).collect();
    let json = serde_json::json!({ "obs": obs, "history": history, "trainer_actions": trainer_actions });
    std::fs::write(dir.join("student_inputs.json"), serde_json::to_string(&json)?)?;
    println!("wrote {}", dir.display());
    Ok(())
}
