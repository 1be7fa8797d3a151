//! Draws `imitation.svg` from an `imitation_log.csv` (for a run stopped between exports):
//! `cargo run --release -p wqm-train --example imitation_plot -- LOG.csv OUT.svg [LAST_ROUND]`.
use wqm_train::imitate::{ImitationRow, IMITATION_COLUMNS};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (log, out) = (args.get(1).map_or("imitation_log.csv", |s| s.as_str()), args.get(2).map_or("imitation.svg", |s| s.as_str()));
    let last: usize = args.get(3).map_or(Ok(usize::MAX), |s| s.parse())?;
    let text = std::fs::read_to_string(log)?;
    let mut lines = text.lines();
    anyhow::ensure!(lines.next() == Some(IMITATION_COLUMNS.join(",").as_str()), "{log}: not an imitation log (header differs)");
    let f = |s: &str| if s.is_empty() { f64::NAN } else { s.parse().unwrap_or(f64::NAN) };
    let mut rows = Vec::new();
    for line in lines {
        let c: Vec<&str> = line.split(',').collect();
        anyhow::ensure!(c.len() == IMITATION_COLUMNS.len(), "{log}: a row has {} cells, expected {}", c.len(), IMITATION_COLUMNS.len());
        let row = ImitationRow {
            round: c[0].parse()?,
            env_steps: c[1].parse()?,
            beta: f(c[2]),
            samples: c[3].parse()?,
            fresh_loss: f(c[4]),
            train_loss: f(c[5]),
            policy_episodes: c[6].parse()?,
            policy_success: f(c[7]),
            policy_failure: f(c[8]),
            expert_episodes: c[9].parse()?,
            expert_success: f(c[10]),
            expert_failure: f(c[11]),
            rollout_s: f(c[12]),
            update_s: f(c[13]),
        };
        if row.round <= last {
            rows.push(row);
        }
    }
    // LOSS=action: the loss axis of a run with `imitation.loss = "action"`.
    let loss = if std::env::var("LOSS").is_ok_and(|l| l == "action") { wqm_train::imitate::ImitationLoss::Action } else { wqm_train::imitate::ImitationLoss::Torque };
    wqm_train::cmd::imitation_svg(std::path::Path::new(out), &rows, loss)?;
    println!("{} rounds drawn into {out}", rows.len());
    Ok(())
}
