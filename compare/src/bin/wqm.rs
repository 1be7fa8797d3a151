//! The `wqm` command-line tool.

use std::path::PathBuf;
use std::process::ExitCode;

use std::io::Write;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use wqm_compare::model_cmd;

/// Whole-body control of a wheeled-quadrupedal manipulator: model-based controllers and learned
/// policies side by side. Every command works on the embedded default robot without arguments.
#[derive(Parser)]
#[command(name = "wqm", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Put controllers through the same scenario trials in the shared simulator and report the
    /// seed's metrics. Without arguments: a short embedded comparison (a few fixed points, every
    /// bundled controller) that prints the summary table.
    Compare(CompareCli),
    /// Train a policy with PPO and the seed's Reward Fusion Module in the shared simulator;
    /// writes the log, curves, checkpoints, `actor.onnx` and `deploy.toml` into `--out`.
    Train {
        /// Training settings (TOML; `OUT/settings.toml` of a run is one). Defaults otherwise.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Continue from a checkpoint (`OUT/checkpoint.json`, or one of `OUT/checkpoints/`). With
        /// nothing left to run (`--iterations` at or below the checkpoint's), the run trains
        /// nothing and writes the checkpoint's files (actor, deploy file, log, curves, checkpoint)
        /// into `--out`: a past checkpoint's export.
        #[arg(long)]
        resume: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "train_out")]
        out: PathBuf,
        /// Total iterations (overrides the settings).
        #[arg(long)]
        iterations: Option<usize>,
        /// Parallel environments (overrides the settings).
        #[arg(long)]
        envs: Option<usize>,
        /// Seed (overrides the settings).
        #[arg(long)]
        seed: Option<u64>,
        /// Task: reach (the seed's) or arm_pose (a small check of the machinery).
        #[arg(long)]
        task: Option<String>,
        /// DAgger rounds of the warm start by imitation of the WBC (overrides
        /// `imitation.rounds`; 0 skips it).
        #[arg(long)]
        imitation_rounds: Option<usize>,
        /// Write wall times as 0 in the log.
        #[arg(long)]
        no_timing: bool,
        /// No line per iteration.
        #[arg(long)]
        quiet: bool,
    },
    /// Write the rerun recording of one trial of a comparison run with `--record` (every
    /// controller of the trial in one recording, drawn from the logged states).
    Replay {
        /// The comparison's output directory.
        dir: PathBuf,
        /// Trial index.
        #[arg(long)]
        trial: u64,
        /// Recording to write (default DIR/replay/trial_<K>.rrd).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Join the output directories of `wqm compare --shard K/N` runs into one.
    Merge {
        /// The shard directories (any order).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Directory to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// The scenario library.
    Scenarios {
        #[command(subcommand)]
        command: ScenarioCommand,
    },
    /// The robot description and its kinematics and dynamics.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
    },
    /// ONNX policies: the raw network.
    Policy {
        #[command(subcommand)]
        command: PolicyCommand,
    },
    /// The shared physics simulation.
    Sim {
        #[command(subcommand)]
        command: SimCommand,
    },
}

#[derive(clap::Args)]
struct CompareCli {
    /// Built-in scenario name or a scenario TOML file (default: fixed_points with a few trials).
    #[arg(long)]
    scenario: Option<String>,
    /// Comma-separated: hqp, wqp, rfm (the bundled policy), policy:FILE.onnx[+ENCODER.onnx][@DEPLOY.toml].
    #[arg(long, default_value = "hqp,wqp,rfm")]
    controllers: String,
    /// Trials (default: the scenario's own number; 4 for the embedded default comparison).
    #[arg(long)]
    trials: Option<usize>,
    /// Base seed; trial k draws from ChaCha8(seed) on stream k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (results do not depend on it; default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run the K-th of N contiguous trial ranges (join them with `wqm merge`).
    #[arg(long, default_value = "1/1")]
    shard: String,
    /// Output directory.
    #[arg(long, default_value = "compare-out")]
    out: PathBuf,
    /// Physics steps (2 ms) per steps.csv row and metrics sample.
    #[arg(long, default_value_t = 10)]
    log_every: usize,
    /// Do not write steps.csv.
    #[arg(long)]
    no_steps: bool,
    /// Leave wall-clock columns empty, so that repeated runs write identical bytes.
    #[arg(long)]
    no_timing: bool,
    /// Whole-body controller settings (TOML; default: the documented defaults).
    #[arg(long)]
    wbc_settings: Option<PathBuf>,
    /// Physics steps (2 ms) per QP controller call, torques held in between (1: 500 Hz).
    #[arg(long, default_value_t = 1)]
    wbc_decimation: usize,
    /// Also write states.csv (configuration, torques, wheel forces per logged step) and a rerun
    /// recording per trial in DIR/replay/ (needs the `viz` feature).
    #[arg(long)]
    record: bool,
    /// Also write states.csv (configuration, torques, wheel forces per logged step),
    /// without the recording: for notebooks, in any build.
    #[arg(long)]
    states: bool,
}

#[derive(Subcommand)]
enum ScenarioCommand {
    /// Name, default trials, duration and description of every built-in scenario.
    List,
    /// The TOML of a built-in scenario (or of a file, resolved with its defaults).
    Show {
        /// Name or TOML file.
        name: String,
    },
}

#[derive(Subcommand)]
enum PolicyCommand {
    /// Evaluate the network on one row per sample; writes one row per sample of the first output.
    Eval {
        /// The ONNX file.
        file: PathBuf,
        /// NAME=FILE.csv: the samples of input NAME, comma-separated floats, one row each.
        #[arg(long = "input", required = true)]
        inputs: Vec<String>,
        /// Output CSV (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Inputs, outputs and shapes, opset, operators and metadata of an ONNX file, and with a
    /// deploy file the resolved contract with every joint mapped by name.
    Inspect {
        /// The ONNX file.
        file: PathBuf,
        /// Deploy TOML (default: FILE.toml beside the ONNX if present, else the contract in the
        /// ONNX metadata if any).
        #[arg(long)]
        deploy: Option<PathBuf>,
        /// JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum SimCommand {
    /// Hold a named pose with joint PD and log one CSV row per physics step.
    Run {
        /// Simulated time, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Named pose to hold (see `wqm model info`).
        #[arg(long, default_value = "stand")]
        pose: String,
        /// Ground: flat or rough.
        #[arg(long, default_value = "flat")]
        terrain: String,
        /// Seed of the rough terrain.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Peak height of the rough terrain, m.
        #[arg(long, default_value_t = 0.02)]
        amplitude: f64,
        /// CSV file to write (t_s, base pose, q_<joint>_rad, fz_<wheel frame>_n).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum ModelCommand {
    /// Name, dimensions, joints in model order, groups, mass, frames and limits.
    Info {
        /// A URDF to load instead of the embedded robot (its `.toml` beside it is read if present).
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// M(q), h(q, v), g(q), and the placement, world-aligned Jacobian and Jdot v of frames.
    Eval {
        /// A URDF to load instead of the embedded robot.
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Configuration [x y z qx qy qz qw, joints in model order], comma-separated.
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// Velocity [v_base, w_base (base frame), joint rates], comma-separated (default zero).
        #[arg(long, allow_hyphen_values = true)]
        v: Option<String>,
        /// Frames to report, comma-separated (default all).
        #[arg(long)]
        frames: Option<String>,
        /// JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line per cause, no backtrace: these are input errors, not bugs.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Compare(c) => {
            use wqm_compare::{compare_cmd, runner, scenario::Scenario};
            let robot = wqm_models::Robot::wqm()?;
            let default_run = c.scenario.is_none();
            let scenario = Scenario::load(c.scenario.as_deref().unwrap_or("fixed_points"))?;
            let trials = c.trials.unwrap_or(if default_run { compare_cmd::DEFAULT_TRIALS } else { scenario.trials });
            if c.wbc_decimation == 0 {
                anyhow::bail!("--wbc-decimation must be at least 1");
            }
            let mut options = runner::RunOptions {
                log_every: c.log_every,
                steps: !c.no_steps,
                timing: !c.no_timing,
                wbc_decimation: c.wbc_decimation,
                states: c.record || c.states,
                ..Default::default()
            };
            if c.record && !cfg!(feature = "viz") {
                anyhow::bail!("--record needs the viz feature: cargo run --release -p wqm-compare --features viz --bin wqm -- compare --record ...");
            }
            if let Some(path) = &c.wbc_settings {
                options.wbc = wqm_wbc::WbcSettings::from_toml_file(path)?;
            }
            let jobs = c.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let args = compare_cmd::CompareArgs {
                scenario,
                controllers: runner::ControllerSpec::parse_list(&c.controllers)?,
                trials,
                seed: c.seed,
                jobs,
                shard: compare_cmd::Shard::parse(&c.shard)?,
                options,
                out: c.out.clone(),
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            };
            let r = compare_cmd::compare(&robot, &args)?;
            print!("{}", r.summary_md);
            #[cfg(feature = "viz")]
            if c.record {
                let dir = c.out.join("replay");
                std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                let range = args.shard.range(trials);
                wqm_compare::replay::record_trials(&robot, &c.out, range.start as u64..range.end as u64, |t| {
                    dir.join(format!("trial_{t}.rrd"))
                })?;
                eprintln!("recordings in {} (open one with `rerun FILE.rrd`)", dir.display());
            }
            eprintln!(
                "{} trials x {} controllers in {:.1} s wall ({} threads); summed over jobs: simulator {:.1} s, controllers {:.1} s; files in {}",
                args.shard.range(trials).len(),
                args.controllers.len(),
                r.wall_s,
                jobs,
                r.sim_s,
                r.ctrl_s,
                c.out.display()
            );
        }
        Command::Replay { dir, trial, out } => {
            #[cfg(feature = "viz")]
            {
                let robot = wqm_models::Robot::wqm()?;
                let out = out.unwrap_or_else(|| dir.join("replay").join(format!("trial_{trial}.rrd")));
                if let Some(parent) = out.parent() {
                    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
                }
                let s = wqm_compare::replay::record(&robot, &dir, trial, &out)?;
                eprintln!(
                    "{}: {} controllers ({}), {} steps each, t = {:.2}..{:.2} s; open it with `rerun {}`",
                    out.display(),
                    s.controllers.len(),
                    s.controllers.join(", "),
                    s.steps,
                    s.time_range_s.0,
                    s.time_range_s.1,
                    out.display()
                );
            }
            #[cfg(not(feature = "viz"))]
            {
                let _ = (dir, trial, out);
                anyhow::bail!("wqm replay needs the viz feature: cargo run --release -p wqm-compare --features viz --bin wqm -- replay ...");
            }
        }
        Command::Train { config, resume, out, iterations, envs, seed, task, imitation_rounds, no_timing, quiet } => {
            let robot = wqm_models::Robot::wqm()?;
            let task = match task.as_deref() {
                None => None,
                Some("reach") => Some(wqm_train::Task::Reach),
                Some("arm_pose") => Some(wqm_train::Task::ArmPose),
                Some(other) => anyhow::bail!("--task {other}: expected reach or arm_pose"),
            };
            let args = wqm_train::cmd::TrainArgs { config, resume, out: out.clone(), iterations, envs, seed, task, imitation_rounds, no_timing, verbose: !quiet };
            let r = wqm_train::cmd::train(&robot, &args)?;
            let o = out.display();
            let spec = if out.join("estimator.onnx").is_file() {
                format!("policy:{o}/actor.onnx+{o}/estimator.onnx@{o}/deploy.toml")
            } else {
                format!("policy:{o}/actor.onnx@{o}/deploy.toml")
            };
            eprintln!("{} iterations, {} environment steps, {:.1} s wall; files in {o} (compare it with --controllers {spec})", r.iterations, r.env_steps, r.wall_s);
        }
        Command::Merge { dirs, out } => {
            let md = wqm_compare::compare_cmd::merge(&dirs, &out)?;
            print!("{md}");
        }
        Command::Scenarios { command: ScenarioCommand::List } => {
            println!("{:<16} {:>7} {:>10}  description", "name", "trials", "duration");
            let mut settles = false;
            for (name, _) in wqm_compare::scenario::BUILTIN {
                let s = wqm_compare::scenario::Scenario::load(name)?;
                let mark = if s.settle_s.is_some() { '+' } else { ' ' };
                settles |= s.settle_s.is_some();
                println!("{:<16} {:>7} {:>8.1} s{mark} {}", s.name, s.trials, s.duration_s, s.description);
            }
            if settles {
                println!("+ at least: a trial lasts until settle_s + hold_window_s after its reference arrived (trials.csv: duration_s)");
            }
        }
        Command::Scenarios { command: ScenarioCommand::Show { name } } => {
            match wqm_compare::scenario::Scenario::builtin_text(&name) {
                Some(text) => print!("{text}"),
                None => {
                    let s = wqm_compare::scenario::Scenario::load(&name)?;
                    print!("{}", toml::to_string(&s)?);
                }
            }
        }
        Command::Policy { command: PolicyCommand::Eval { file, inputs, out } } => {
            let mut net = wqm_policy::Network::load(&file)?;
            let mut given = Vec::new();
            for spec in &inputs {
                let (name, path) = spec
                    .split_once('=')
                    .with_context(|| format!("--input '{spec}' must be NAME=FILE.csv"))?;
                given.push((name.to_string(), wqm_compare::policy_cmd::read_rows(std::path::Path::new(path))?));
            }
            let n = match &out {
                Some(path) => {
                    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
                    let mut w = std::io::BufWriter::new(file);
                    let n = wqm_compare::policy_cmd::eval(&mut net, &given, &mut w)?;
                    w.flush()?;
                    n
                }
                None => wqm_compare::policy_cmd::eval(&mut net, &given, &mut std::io::stdout().lock())?,
            };
            eprintln!("{n} samples evaluated");
        }
        Command::Policy { command: PolicyCommand::Inspect { file, deploy, json } } => {
            let net = wqm_policy::Network::load(&file)?;
            let deploy = deploy.or_else(|| Some(file.with_extension("toml")).filter(|p| p.exists()));
            let contract = match &deploy {
                Some(path) => {
                    let robot = wqm_models::Robot::wqm()?;
                    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
                    let c = wqm_policy::Contract::from_toml(&text, &path.display().to_string(), &robot)?;
                    // Check every dimension against the network (a one-graph policy).
                    wqm_policy::PolicyController::new("inspect", &robot, c.clone(), wqm_policy::Network::load(&file)?, None)?;
                    Some((robot, c))
                }
                None => {
                    let robot = wqm_models::Robot::wqm()?;
                    match wqm_policy::Contract::from_metadata(&net.metadata, &robot) {
                        Some(c) => Some((robot, c?)),
                        None => None,
                    }
                }
            };
            if json {
                let value = serde_json::json!({
                    "opset": net.opset,
                    "producer": net.producer,
                    "operators": net.operators,
                    "inputs": net.inputs,
                    "outputs": net.outputs,
                    "metadata": net.metadata,
                    "contract": contract.as_ref().map(|(robot, c)| serde_json::json!({
                        "decimation": c.config.decimation,
                        "observation_dim": c.obs_dim,
                        "history_length": c.config.history_length,
                        "history_frame_dim": c.history_frame_dim,
                        "joints": wqm_compare::policy_cmd::mapped_joints(robot, c),
                    })),
                });
                println!("{}", serde_json::to_string_pretty(&value)?);
            } else {
                print!("{}", wqm_compare::policy_cmd::inspect(&net));
                if let Some((robot, c)) = &contract {
                    print!("{}", wqm_compare::policy_cmd::contract_table(robot, c));
                }
            }
        }
        Command::Sim { command: SimCommand::Run { seconds, pose, terrain, seed, amplitude, out } } => {
            let robot = wqm_models::Robot::wqm()?;
            let args = wqm_compare::sim_cmd::RunArgs { seconds, pose, terrain, seed, amplitude_m: amplitude };
            let summary = match &out {
                Some(path) => {
                    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
                    let mut w = std::io::BufWriter::new(file);
                    let s = wqm_compare::sim_cmd::run(&robot, &args, Some(&mut w))?;
                    w.flush()?;
                    s
                }
                None => wqm_compare::sim_cmd::run(&robot, &args, None)?,
            };
            eprintln!(
                "{} steps, {:.2} s simulated in {:.2} s of stepping: real-time factor {:.1}; base z {:.4} m, drift {:.4} m{}",
                summary.steps,
                seconds,
                summary.wall_s,
                seconds / summary.wall_s.max(1e-9),
                summary.final_base_z_m,
                summary.drift_m,
                summary.failure.map_or(String::new(), |f| format!("; failure: {f}"))
            );
        }
        Command::Model { command } => match command {
            ModelCommand::Info { urdf, json } => {
                let loaded = model_cmd::load(urdf.as_deref())?;
                let info = model_cmd::info(&loaded);
                if json {
                    println!("{}", serde_json::to_string_pretty(&info)?);
                } else {
                    print!("{}", model_cmd::info_table(&info));
                }
            }
            ModelCommand::Eval { urdf, q, v, frames, json } => {
                let loaded = model_cmd::load(urdf.as_deref())?;
                let q = model_cmd::parse_list(&q, "q")?;
                let v = v.map(|v| model_cmd::parse_list(&v, "v")).transpose()?;
                let frames: Option<Vec<String>> =
                    frames.map(|f| f.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect());
                let e = model_cmd::eval(&loaded.model, &q, v.as_deref(), frames.as_deref())?;
                if json {
                    println!("{}", serde_json::to_string(&e)?);
                } else {
                    print!("{}", model_cmd::eval_table(&loaded.model, &e));
                }
            }
        },
    }
    Ok(())
}
