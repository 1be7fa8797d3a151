//! The `wqm` command-line tool.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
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
    /// The robot description and its kinematics and dynamics.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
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
