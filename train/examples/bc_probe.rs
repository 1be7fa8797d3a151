//! Probes an imitation checkpoint: the policy acts in one environment, the expert (the run's
//! own `imitation.expert_wbc`, and its IK arm labels where it used them) labels its states;
//! prints the action error per step with the trunk's height and the EE error, how the episode
//! ends, and the loss per joint group (the run's loss weights, mean over the steps).
//! `cargo run --release -p wqm-train --example bc_probe -- CHECKPOINT.json [STEPS] [EPISODES]`
use wqm_train::imitate::{loss_weights, Expert};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::PathBuf::from(args.get(1).map_or("checkpoint.json", |s| s.as_str()));
    let steps: usize = args.get(2).map_or(Ok(200), |s| s.parse())?;
    let episodes: usize = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let robot = wqm_models::Robot::wqm()?;
    let mut ck = wqm_train::read_checkpoint(&path)?;
    ck.settings.envs = 1;
    let mut t = wqm_train::Trainer::resume(&robot, ck, None)?;
    let contract = t.contract().clone();
    let im = t.settings.imitation.clone();
    let mut expert = Expert::new(&robot, im.expert, im.expert_wbc.clone(), im.lookahead)?.with_labels(&robot, &contract, &im)?;
    let weights = loss_weights(&contract, im.loss);
    let period = t.envs().envs()[0].decimation() as f64 * t.settings.env.sim.dt_s;
    let names: Vec<String> = contract.config.joint_names.clone();
    let group = |k: usize| -> usize {
        let n = &names[k];
        if contract.is_wheel[k] {
            3
        } else if n.starts_with("arm_j") {
            if n.as_str() >= "arm_j4" { 2 } else { 1 }
        } else {
            0
        }
    };
    let groups = ["legs", "arm j1-j3", "wrist j4-j6", "wheels"];
    let (mut sum, mut count) = ([0.0f64; 4], [0usize; 4]);
    let mut label = vec![0.0f32; contract.joint_map.len()];
    for ep in 0..episodes {
        expert.reset(&t.envs().envs()[0]);
        for k in 0..steps {
            let a = t.act_mean(0);
            expert.label(&t.envs().envs()[0], &contract, period, &mut label);
            let err: Vec<f32> = a.iter().zip(&label).map(|(x, y)| x - y).collect();
            for (j, e) in err.iter().enumerate() {
                let w = (e * weights[j]) as f64;
                sum[group(j)] += w * w;
                count[group(j)] += 1;
            }
            let worst = err.iter().enumerate().max_by(|x, y| x.1.abs().total_cmp(&y.1.abs())).map(|(i, e)| (i, *e)).unwrap_or((0, 0.0));
            let rms = (err.iter().map(|e| e * e).sum::<f32>() / err.len() as f32).sqrt();
            let out = t.envs_mut().envs_mut()[0].step(&a).map_err(anyhow::Error::msg)?;
            if episodes == 1 && (k % 10 == 0 || out.episode.is_some()) {
                let env0 = &t.envs().envs()[0];
                let (z, (p, r)) = (env0.with_measurement(|m, _| m.q[2]), env0.ee_error());
                println!("step {k}: rms {rms:.4} worst joint {} err {:.4} label {:.4}; trunk height {z:.3} m, EE error {p:.3} m {r:.3} rad", names[worst.0], worst.1, label[worst.0]);
                if std::env::var("ARM").is_ok() {
                    let arm: Vec<String> = (0..names.len()).filter(|&j| group(j) == 1 || group(j) == 2).map(|j| format!("{}:{:+.3}/{:+.3}", &names[j][4..], a[j], label[j])).collect();
                    println!("  ee error {p:.3} m {r:.3} rad; arm action/label {}", arm.join(" "));
                }
            }
            if let Some(e) = out.episode {
                println!("episode {ep} ended at {k}: failed {} success {}", e.failed, e.success);
                break;
            }
        }
        t.envs_mut().reset_all().map_err(anyhow::Error::msg)?;
    }
    for (g, name) in groups.iter().enumerate() {
        println!("{name}: loss {:.5} over {} actions", sum[g] / count[g].max(1) as f64, count[g]);
    }
    Ok(())
}
