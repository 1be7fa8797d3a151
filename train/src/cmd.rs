//! `wqm train`: a training run into a directory, resumable from its checkpoints.
//!
//! ```text
//! OUT/settings.toml        the resolved TrainSettings (run it again with --config)
//! OUT/train_log.csv        one row per iteration (LOG_COLUMNS)
//! OUT/curves.svg           episode return, success and failure rate, action std per iteration
//! OUT/imitation_log.csv    one row per DAgger round of the imitation warm start (IMITATION_COLUMNS)
//! OUT/imitation.svg        the policy's and the expert's outcomes and the imitation loss per round
//! OUT/checkpoint.json      the latest checkpoint (--resume OUT/checkpoint.json)
//! OUT/checkpoints/iter_NNNNN.json   every --checkpoint-every iterations
//! OUT/actor.onnx           the actor, normaliser inside, deploy TOML in its metadata
//! OUT/estimator.onnx       a student's history estimator (network.latent_dim > 0)
//! OUT/deploy.toml          the deploy contract (what `policy:OUT/actor.onnx@OUT/deploy.toml` reads)
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::prelude::*;
use wqm_models::Robot;

use crate::imitate::{imitation_csv, Imitation, ImitationRow};
use crate::trainer::{read_checkpoint, LogRow, TrainSettings, Trainer};

/// What `wqm train` was asked.
#[derive(Clone, Debug, Default)]
pub struct TrainArgs {
    /// Settings file (TOML of [`TrainSettings`]); defaults otherwise.
    pub config: Option<PathBuf>,
    /// Continue from this checkpoint (its settings, unless `config` is given too).
    pub resume: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// Overrides of the settings.
    pub iterations: Option<usize>,
    /// Number of environments.
    pub envs: Option<usize>,
    /// Seed.
    pub seed: Option<u64>,
    /// DAgger rounds of the imitation warm start (`imitation.rounds`).
    pub imitation_rounds: Option<usize>,
    /// Task (`reach` or `arm_pose`).
    pub task: Option<crate::env::Task>,
    /// Write wall times as 0 (for byte comparisons of runs).
    pub no_timing: bool,
    /// Print one line per iteration.
    pub verbose: bool,
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct TrainReport {
    /// The last log row.
    pub last: Option<LogRow>,
    /// Iterations done in total.
    pub iterations: usize,
    /// Environment steps done in total.
    pub env_steps: u64,
    /// Wall time of this invocation, s.
    pub wall_s: f64,
}

fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs (or continues) a training run and writes its files.
pub fn train(robot: &Robot, args: &TrainArgs) -> Result<TrainReport> {
    let t0 = std::time::Instant::now();
    let config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            Some(toml::from_str::<TrainSettings>(&text).with_context(|| format!("{}: not valid training settings", path.display()))?)
        }
        None => None,
    };
    let apply = |mut s: TrainSettings| {
        if let Some(n) = args.iterations {
            s.iterations = n;
        }
        if let Some(n) = args.envs {
            s.envs = n;
        }
        if let Some(n) = args.seed {
            s.seed = n;
        }
        if let Some(t) = args.task {
            s.env.task = t;
        }
        if let Some(r) = args.imitation_rounds {
            s.imitation.rounds = r;
        }
        s
    };
    let resumed = args.resume.is_some();
    let mut trainer = match &args.resume {
        Some(path) => {
            let mut ck = read_checkpoint(path)?;
            ck.settings = apply(config.unwrap_or(ck.settings));
            Trainer::resume(robot, ck, None)?
        }
        None => Trainer::new(robot, apply(config.unwrap_or_default()))?,
    };
    std::fs::create_dir_all(args.out.join("checkpoints")).with_context(|| format!("cannot create {}", args.out.display()))?;
    write(&args.out.join("settings.toml"), toml::to_string(&trainer.settings).context("settings TOML")?)?;
    let total = trainer.settings.iterations;
    let every = trainer.settings.checkpoint_every.max(1);
    let save = |t: &Trainer| -> Result<()> {
        let json = serde_json::to_string(&t.checkpoint()).context("checkpoint JSON")?;
        write(&args.out.join("checkpoint.json"), &json)?;
        if t.iteration.is_multiple_of(every) || t.iteration >= total {
            write(&args.out.join("checkpoints").join(format!("iter_{:05}.json", t.iteration)), &json)?;
        }
        write(&args.out.join("train_log.csv"), t.log_csv(!args.no_timing))?;
        let e = t.export()?;
        write(&args.out.join("actor.onnx"), e.actor)?;
        if let Some(est) = e.estimator {
            write(&args.out.join("estimator.onnx"), est)?;
        }
        write(&args.out.join("deploy.toml"), e.deploy)?;
        curves_svg(&args.out.join("curves.svg"), &t.log)
    };
    // The iteration whose files were written last.
    let mut saved_at = None;
    // The imitation warm start (fresh runs only: a resumed run continues PPO).
    if !resumed && trainer.settings.imitation.rounds > 0 {
        let settings = trainer.settings.imitation.clone();
        let mut im = Imitation::new(robot, &mut trainer, settings)?;
        let rounds = im.settings.rounds;
        while im.round < rounds {
            let r = im.round(&mut trainer)?;
            if args.verbose {
                eprintln!(
                    "imitation {:>4}/{rounds}  steps {:>9}  beta {:.2}  samples {:>7}  fresh {:.4}  loss {:.4}  policy success {:.2} fail {:.2} ({} eps)  expert success {:.2} fail {:.2} ({} eps)  {:.1}+{:.1} s",
                    r.round, r.env_steps, r.beta, r.samples, r.fresh_loss, r.train_loss, r.policy_success, r.policy_failure, r.policy_episodes,
                    r.expert_success, r.expert_failure, r.expert_episodes, r.rollout_s, r.update_s
                );
            }
            write(&args.out.join("imitation_log.csv"), imitation_csv(&im.log, !args.no_timing))?;
            if im.round.is_multiple_of(every) || im.round >= rounds {
                let e = trainer.export()?;
                write(&args.out.join("actor.onnx"), e.actor)?;
                write(&args.out.join("deploy.toml"), e.deploy)?;
                write(&args.out.join("checkpoint.json"), serde_json::to_string(&trainer.checkpoint()).context("checkpoint JSON")?)?;
                imitation_svg(&args.out.join("imitation.svg"), &im.log, im.settings.loss)?;
            }
        }
        if im.settings.final_updates > 0 {
            let (before, after) = im.final_fit(&mut trainer);
            if args.verbose {
                eprintln!("imitation final fit: {} Adam steps, loss on the {} aggregated states {before:.4} -> {after:.4}", im.settings.final_updates, im.samples());
            }
            write(&args.out.join("imitation_final_fit.csv"), format!("final_updates,samples,loss_before,loss_after\n{},{},{before},{after}\n", im.settings.final_updates, im.samples()))?;
        }
        // `save` exports the actor as it stands now, after the final fit.
        im.finish(&mut trainer)?;
        save(&trainer)?;
        saved_at = Some(trainer.iteration);
    }
    while trainer.iteration < total {
        let r = trainer.iterate()?;
        if args.verbose {
            eprintln!(
                "iter {:>5}/{total}  steps {:>9}  reward {:>8.4}  return {:>8.2}  success {:>5.2}  fail {:>5.2}  kl {:.4}  lr {:.2e}  std {:.3}  {:.0} steps/s",
                r.iteration, r.env_steps, r.mean_reward, r.episode_return, r.success_rate, r.failure_rate, r.kl, r.learning_rate, r.action_std, r.env_steps_per_s
            );
        }
        if trainer.iteration.is_multiple_of(every) || trainer.iteration >= total {
            save(&trainer)?;
            saved_at = Some(trainer.iteration);
        }
    }
    // A run with nothing left to do (a checkpoint resumed at or past `--iterations`) still
    // writes its files: that is how a past checkpoint is exported.
    if saved_at != Some(trainer.iteration) {
        save(&trainer)?;
    }
    Ok(TrainReport { last: trainer.log.last().cloned(), iterations: trainer.iteration, env_steps: trainer.env_steps, wall_s: t0.elapsed().as_secs_f64() })
}

/// Imitation curves: the policy's and the expert's success and failure rates, and the loss on
/// fresh states and in training, per round.
pub fn imitation_svg(path: &Path, log: &[ImitationRow], loss: crate::imitate::ImitationLoss) -> Result<()> {
    let loss_title = match loss {
        crate::imitate::ImitationLoss::Torque => "imitation loss (PD torque error / torque limit, squared)",
        crate::imitate::ImitationLoss::Action => "imitation loss (action error, squared)",
    };
    type Pick = fn(&ImitationRow) -> f64;
    let specs: Vec<(&str, Vec<(&str, Pick)>)> = vec![
        (
            "episode outcome (DAgger)",
            vec![
                ("policy success", |r| r.policy_success),
                ("policy failure", |r| r.policy_failure),
                ("expert success", |r| r.expert_success),
                ("expert failure", |r| r.expert_failure),
            ],
        ),
        (loss_title, vec![("on fresh states", |r| r.fresh_loss), ("training", |r| r.train_loss)]),
    ];
    panels_svg(path, 480, "round", log, |r| r.round as f64, &specs)
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plot: {e:?}")
}

/// Training curves: mean episode return, success and failure rates, action std per iteration.
pub fn curves_svg(path: &Path, log: &[LogRow]) -> Result<()> {
    type Pick = fn(&LogRow) -> f64;
    let specs: Vec<(&str, Vec<(&str, Pick)>)> = vec![
        ("mean episode return", vec![("return", |r| r.episode_return)]),
        ("episode outcome", vec![("success rate", |r| r.success_rate), ("failure rate", |r| r.failure_rate)]),
        ("action std / mean reward per step", vec![("action std", |r| r.action_std), ("mean reward", |r| r.mean_reward)]),
    ];
    panels_svg(path, 720, "iteration", log, |r| r.iteration as f64, &specs)
}

/// A panel: its title and its named series, each a value of a row.
type Panel<'a, T> = (&'a str, Vec<(&'a str, fn(&T) -> f64)>);

/// One panel per `(title, series)` stacked in an SVG 900 px wide and `height` high, each series a
/// line of `rows` over `x` (non-finite values left out), the y range covering the values and 0.
fn panels_svg<T>(path: &Path, height: u32, x_desc: &str, rows: &[T], x: fn(&T) -> f64, specs: &[Panel<'_, T>]) -> Result<()> {
    let root = SVGBackend::new(path, (900, height)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((specs.len(), 1));
    let x_max = rows.last().map_or(1.0, x).max(1.0);
    for (panel, (title, series)) in panels.iter().zip(specs) {
        let values: Vec<f64> = series.iter().flat_map(|(_, f)| rows.iter().map(f)).filter(|v| v.is_finite()).collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min).min(0.0);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max).max(lo + 1e-6);
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(panel)
            .caption(*title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart.configure_mesh().x_desc(x_desc).draw().map_err(err)?;
        for (i, (name, f)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts: Vec<(f64, f64)> = rows.iter().filter(|r| f(r).is_finite()).map(|r| (x(r), f(r))).collect();
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
