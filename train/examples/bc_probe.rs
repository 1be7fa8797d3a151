//! Probes an imitation checkpoint: the policy acts in one environment, the expert labels its
//! states; prints the action error per step and how the episode ends.
//! `cargo run --release -p wqm-train --example bc_probe -- CHECKPOINT.json [STEPS]`
use wqm_train::imitate::Expert;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::PathBuf::from(args.get(1).map_or("checkpoint.json", |s| s.as_str()));
    let steps: usize = args.get(2).map_or(Ok(200), |s| s.parse())?;
    let robot = wqm_models::Robot::wqm()?;
    let mut ck = wqm_train::read_checkpoint(&path)?;
    ck.settings.envs = 1;
    let mut t = wqm_train::Trainer::resume(&robot, ck, None)?;
    let contract = t.contract().clone();
    let mut expert = Expert::new(&robot, t.settings.imitation.expert, wqm_wbc::WbcSettings::default(), t.settings.imitation.lookahead)?;
    let period = t.envs().envs()[0].decimation() as f64 * t.settings.env.sim.dt_s;
    expert.reset(&t.envs().envs()[0]);
    let mut label = vec![0.0f32; contract.joint_map.len()];
    for k in 0..steps {
        let a = t.act_mean(0);
        expert.label(&t.envs().envs()[0], &contract, period, &mut label);
        let err: Vec<f32> = a.iter().zip(&label).map(|(x, y)| x - y).collect();
        let worst = err.iter().enumerate().max_by(|x, y| x.1.abs().total_cmp(&y.1.abs())).map(|(i, e)| (i, *e)).unwrap_or((0, 0.0));
        let rms = (err.iter().map(|e| e * e).sum::<f32>() / err.len() as f32).sqrt();
        let out = t.envs_mut().envs_mut()[0].step(&a).map_err(anyhow::Error::msg)?;
        if k % 10 == 0 || out.episode.is_some() {
            println!("step {k}: rms {rms:.4} worst joint {} err {:.4} label {:.4}", worst.0, worst.1, label[worst.0]);
        }
        if let Some(e) = out.episode {
            println!("episode ended at {k}: failed {} success {}", e.failed, e.success);
            break;
        }
    }
    Ok(())
}
