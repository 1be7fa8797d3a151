//! `wqm compare` and `wqm merge`: every controller through the same trials, in parallel, into
//! the files of `--out DIR`.
//!
//! Jobs are (trial, controller) pairs in trial-major order; they run on a rayon pool of
//! `--jobs` threads in chunks, and each chunk's rows are written in job order, so every file is
//! the same whatever `--jobs` is. `--shard K/N` runs the K-th of N contiguous trial ranges;
//! `wqm merge` joins shards back into the files an unsharded run writes.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wqm_models::Robot;

use crate::output::{read_trials, summaries, summary_csv, summary_md, trials_csv, TrialRow};
use crate::plots::{self, ErrorCurves};
use crate::runner::{
    run_trial, stand_placements, state_columns, ControllerSpec, RunOptions, TrialOutput, STEP_COLUMNS,
};
use crate::scenario::Scenario;

/// Trials of the embedded default comparison (`wqm compare` without `--scenario`).
pub const DEFAULT_TRIALS: usize = 4;

/// Jobs per chunk and thread: bounds the rows held in memory before they are written.
const CHUNK_PER_THREAD: usize = 4;

/// A shard: the `index`-th (1-based) of `count` contiguous trial ranges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 1-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `K/N`.
    pub fn parse(s: &str) -> Result<Self> {
        let parsed = s.split_once('/').and_then(|(k, n)| {
            Some((
                k.trim().parse::<usize>().ok()?,
                n.trim().parse::<usize>().ok()?,
            ))
        });
        match parsed {
            Some((index, count)) if count >= 1 && (1..=count).contains(&index) => {
                Ok(Self { index, count })
            }
            _ => bail!("--shard '{s}': expected K/N with 1 <= K <= N, e.g. 2/4"),
        }
    }

    /// The trial range of this shard out of `trials`.
    pub fn range(&self, trials: usize) -> std::ops::Range<usize> {
        (self.index - 1) * trials / self.count..self.index * trials / self.count
    }
}

/// What `wqm compare` was asked.
#[derive(Clone, Debug)]
pub struct CompareArgs {
    /// The scenario.
    pub scenario: Scenario,
    /// The controllers, in table order.
    pub controllers: Vec<ControllerSpec>,
    /// Trials in the whole run (all shards).
    pub trials: usize,
    /// Base seed.
    pub seed: u64,
    /// Worker threads.
    pub jobs: usize,
    /// This run's shard.
    pub shard: Shard,
    /// Trial options.
    pub options: RunOptions,
    /// Output directory.
    pub out: PathBuf,
    /// Draw a progress bar on a terminal.
    pub progress: bool,
}

/// The manifest: everything needed to rerun or to check a merge.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// `wqm` version.
    pub wqm_version: String,
    /// Git revision the binary was built from (`-dirty` with uncommitted changes).
    pub git_revision: String,
    /// Versions of the solver, simulator and inference crates.
    pub crates: std::collections::BTreeMap<String, String>,
    /// The resolved scenario.
    pub scenario: Scenario,
    /// Controllers: name and the spec as written.
    pub controllers: Vec<(String, String)>,
    /// Base seed.
    pub seed: u64,
    /// Trials of the whole run.
    pub trials: usize,
    /// This run's shard and its trials `[start, end)`.
    pub shard: Shard,
    /// Trials `[start, end)` in this directory.
    pub trial_range: (usize, usize),
    /// Physics steps per logged row.
    pub log_every: usize,
    /// Whether `steps.csv` was written.
    pub steps: bool,
    /// Whether `states.csv` was written.
    #[serde(default)]
    pub states: bool,
    /// Whether wall-clock columns were written.
    pub timing: bool,
    /// A fallback this long fails the trial, s.
    pub fallback_fail_s: f64,
    /// Physics steps per QP controller call.
    #[serde(default = "one")]
    pub wbc_decimation: usize,
    /// Simulator settings (TOML text).
    pub sim_settings: String,
    /// Whole-body controller settings (TOML text).
    pub wbc_settings: String,
    /// RFM settings of the reward score (TOML text).
    #[serde(default)]
    pub rfm_settings: String,
    /// Worker threads used (does not change results).
    pub jobs: usize,
    /// Wall time of the run, s (absent without timing).
    pub wall_s: Option<f64>,
    /// Directories merged into this one.
    #[serde(default)]
    pub merged_from: Vec<String>,
}

fn one() -> usize {
    1
}

/// Crate versions recorded in the manifest (from the lock file at build time).
fn crate_versions() -> std::collections::BTreeMap<String, String> {
    env!("WQM_CRATE_VERSIONS")
        .split(';')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct CompareResult {
    /// The trials table rows.
    pub rows: Vec<TrialRow>,
    /// `summary.md`.
    pub summary_md: String,
    /// Wall time, s.
    pub wall_s: f64,
    /// Summed wall time in the simulator and in the controllers, s.
    pub sim_s: f64,
    /// Summed wall time in the controllers, s.
    pub ctrl_s: f64,
}

fn create(dir: &Path, name: &str) -> Result<std::io::BufWriter<std::fs::File>> {
    let path = dir.join(name);
    let f = std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    Ok(std::io::BufWriter::new(f))
}

fn write_file(dir: &Path, name: &str, text: &str) -> Result<()> {
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// Runs the comparison and writes the output directory.
pub fn compare(robot: &Robot, args: &CompareArgs) -> Result<CompareResult> {
    let start = Instant::now();
    if args.trials == 0 {
        bail!("--trials must be at least 1");
    }
    if args.options.log_every == 0 {
        bail!("--log-every must be at least 1");
    }
    // Every controller is built once up front, so a bad file fails before any trial runs.
    for c in &args.controllers {
        c.build(robot, &args.options.wbc)
            .with_context(|| format!("controller {}", c.name()))?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let range = args.shard.range(args.trials);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.max(1))
        .build()
        .context("thread pool")?;
    let (world_from_base, stand_ee, _) = stand_placements(robot)?;
    let trials = pool.install(|| {
        range
            .clone()
            .into_par_iter()
            .map(|t| {
                args.scenario
                    .realise(robot, &world_from_base, &stand_ee, args.seed, t as u64)
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let jobs: Vec<(usize, usize)> = (0..trials.len())
        .flat_map(|t| (0..args.controllers.len()).map(move |c| (t, c)))
        .collect();
    let bar = if args.progress {
        indicatif::ProgressBar::new(jobs.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} trials x controllers, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut steps = if args.options.steps {
        let mut w = create(&args.out, "steps.csv")?;
        writeln!(w, "{}", STEP_COLUMNS.join(","))?;
        Some(w)
    } else {
        None
    };
    let mut states = if args.options.states {
        let mut w = create(&args.out, "states.csv")?;
        writeln!(w, "{}", state_columns(robot).join(","))?;
        Some(w)
    } else {
        None
    };
    let mut rows = Vec::with_capacity(jobs.len());
    let mut curves = ErrorCurves::default();
    let (mut sim_s, mut ctrl_s) = (0.0, 0.0);
    for chunk in jobs.chunks(CHUNK_PER_THREAD * args.jobs.max(1)) {
        let outputs: Vec<TrialOutput> = pool.install(|| {
            chunk
                .par_iter()
                .map(|&(t, c)| {
                    let o = run_trial(
                        robot,
                        &args.scenario,
                        &trials[t],
                        &args.controllers[c],
                        &args.options,
                    );
                    bar.inc(1);
                    o
                })
                .collect::<Result<Vec<_>>>()
        })?;
        for o in outputs {
            if let Some(w) = steps.as_mut() {
                w.write_all(o.steps_csv.as_bytes())?;
            }
            if let Some(w) = states.as_mut() {
                w.write_all(o.states_csv.as_bytes())?;
            }
            if o.row.summary.success {
                curves.add(&o.row.controller, &o.series);
            }
            sim_s += o.sim_wall_s;
            ctrl_s += o.ctrl_wall_s;
            rows.push(o.row);
        }
    }
    bar.finish_and_clear();
    for w in [steps, states].into_iter().flatten() {
        w.into_inner().map_err(|e| e.into_error()).context("writing steps.csv / states.csv")?;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let manifest = Manifest {
        wqm_version: env!("CARGO_PKG_VERSION").to_string(),
        git_revision: env!("WQM_GIT_REVISION").to_string(),
        crates: crate_versions(),
        scenario: args.scenario.clone(),
        controllers: args
            .controllers
            .iter()
            .map(|c| (c.name().to_string(), c.spec_string()))
            .collect(),
        seed: args.seed,
        trials: args.trials,
        shard: args.shard,
        trial_range: (range.start, range.end),
        log_every: args.options.log_every,
        steps: args.options.steps,
        states: args.options.states,
        timing: args.options.timing,
        fallback_fail_s: args.options.fallback_fail_s,
        wbc_decimation: args.options.wbc_decimation,
        sim_settings: toml::to_string(&args.options.sim).context("simulator settings")?,
        wbc_settings: args.options.wbc.to_toml(),
        rfm_settings: toml::to_string(&args.options.rfm).context("RFM settings")?,
        jobs: args.jobs,
        wall_s: args.options.timing.then_some(wall_s),
        merged_from: vec![],
    };
    let md = write_tables(
        &args.out,
        &args.scenario.name,
        &rows,
        &manifest,
        Some(&curves),
    )?;
    Ok(CompareResult {
        rows,
        summary_md: md,
        wall_s,
        sim_s,
        ctrl_s,
    })
}

/// Writes `trials.csv`, `summary.csv`, `summary.md`, `manifest.json` and the plots (the error
/// curves only when given); returns `summary.md`.
fn write_tables(
    dir: &Path,
    scenario: &str,
    rows: &[TrialRow],
    manifest: &Manifest,
    curves: Option<&ErrorCurves>,
) -> Result<String> {
    write_file(dir, "trials.csv", &trials_csv(rows))?;
    let s = summaries(rows);
    plots::summary_svg(&dir.join("summary.svg"), scenario, &s)?;
    if let Some(c) = curves {
        plots::ee_error_svg(&dir.join("ee_error.svg"), scenario, c)?;
    }
    write_file(dir, "summary.csv", &summary_csv(&s))?;
    let md = summary_md(scenario, &s);
    write_file(dir, "summary.md", &md)?;
    write_file(
        dir,
        "manifest.json",
        &(serde_json::to_string_pretty(manifest)? + "\n"),
    )?;
    Ok(md)
}

fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join("manifest.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a wqm compare manifest", path.display()))
}

/// Writes `out/name`: the header, then every shard's rows in order (each shard's header
/// checked); `each` sees every shard's text.
fn concat_csv(
    parts: &[(PathBuf, Manifest)],
    out: &Path,
    name: &str,
    header: &str,
    mut each: impl FnMut(&Path, &str) -> Result<()>,
) -> Result<()> {
    let mut w = create(out, name)?;
    writeln!(w, "{header}")?;
    for (dir, _) in parts {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.split_inclusive('\n');
        if lines.next().map(str::trim_end) != Some(header) {
            bail!("{}: header is not the {name} header", path.display());
        }
        for l in lines {
            w.write_all(l.as_bytes())?;
        }
        each(&path, &text)?;
    }
    w.flush()?;
    Ok(())
}

/// Joins the output directories of the shards of one run into `out`; returns `summary.md`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<String> {
    if dirs.is_empty() {
        bail!("wqm merge: give the shard directories to join");
    }
    let mut parts = dirs
        .iter()
        .map(|d| Ok((d.clone(), read_manifest(d)?)))
        .collect::<Result<Vec<_>>>()?;
    parts.sort_by_key(|(_, m)| m.trial_range.0);
    let first = parts[0].1.clone();
    let mut next = 0;
    for (dir, m) in &parts {
        let same = m.scenario == first.scenario
            && m.controllers == first.controllers
            && m.seed == first.seed
            && m.trials == first.trials
            && m.log_every == first.log_every
            && m.steps == first.steps
            && m.states == first.states
            && m.timing == first.timing
            && m.sim_settings == first.sim_settings
            && m.wbc_settings == first.wbc_settings
            && m.rfm_settings == first.rfm_settings
            && m.fallback_fail_s == first.fallback_fail_s
            && m.wbc_decimation == first.wbc_decimation;
        if !same {
            bail!(
                "{} is not a shard of the same run as {} (scenario, controllers, seed, trials and settings must match)",
                dir.display(),
                parts[0].0.display()
            );
        }
        if m.trial_range.0 != next {
            bail!(
                "{}: trials start at {}, expected {next} (a shard is missing or given twice)",
                dir.display(),
                m.trial_range.0
            );
        }
        next = m.trial_range.1;
    }
    if next != first.trials {
        bail!(
            "the shards cover trials 0..{next} of {}: a shard is missing",
            first.trials
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut rows = Vec::new();
    for (dir, _) in &parts {
        let path = dir.join("trials.csv");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        rows.extend(read_trials(&text, &path.display().to_string())?);
    }
    let mut curves = None;
    if first.steps {
        let ok: Vec<(String, u64)> = rows
            .iter()
            .filter(|r| r.summary.success)
            .map(|r| (r.controller.clone(), r.trial))
            .collect();
        let mut c = ErrorCurves::default();
        // Shards hold distinct trials in order: the sums add up as in the unsharded run.
        concat_csv(&parts, out, "steps.csv", &STEP_COLUMNS.join(","), |path, text| {
            c.add_steps_csv(text, &ok).with_context(|| format!("{}", path.display()))
        })?;
        curves = Some(c);
    }
    if first.states {
        let robot = Robot::wqm()?;
        concat_csv(&parts, out, "states.csv", &state_columns(&robot).join(","), |_, _| Ok(()))?;
    }
    let manifest = Manifest {
        shard: Shard { index: 1, count: 1 },
        trial_range: (0, first.trials),
        wall_s: None,
        merged_from: parts.iter().map(|(d, _)| d.display().to_string()).collect(),
        ..first.clone()
    };
    write_tables(out, &first.scenario.name, &rows, &manifest, curves.as_ref())
}
