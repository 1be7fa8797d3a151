//! Replays of comparison trials as rerun recordings (feature `viz`), drawn from the logged
//! states of `states.csv` (never re-simulated), so they show what the metrics saw.
//!
//! One recording per trial holds every controller of it, each under its own entity path:
//! `<controller>/robot/shape_<i>` (the URDF collision shapes, posed by forward kinematics of
//! the logged configuration), `<controller>/ee` and `<controller>/target` (frames with axes),
//! `<controller>/contacts` (wheel normal forces as arrows, 1 m per 500 N), and the time series
//! `<controller>/plots/{ee_pos_err_m, ee_rot_err_rad, phase_d, tau/<joint>}`; `world/terrain`
//! is the trial's ground. Time is the `sim_time` timeline in simulation seconds, at the rate the
//! states were logged (`--log-every`, default 50 Hz).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use nalgebra::DVector;
use wqm_models::{Data, Geometry, Robot};
use wqm_sim::Terrain;

use crate::compare_cmd::Manifest;
use crate::runner::stand_placements;

/// Newtons per metre of the contact-force arrows.
const FORCE_SCALE_N_PER_M: f64 = 500.0;

/// Rows of one trial with their header (only what a replay needs).
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn col(&self, name: &str) -> Result<usize> {
        self.header.iter().position(|h| h == name).with_context(|| format!("no column {name}"))
    }
}

/// Streams a wqm CSV (trial-major, as `wqm compare` writes it) one trial's rows at a time, so a
/// replay of many trials reads each file once and holds one trial in memory.
struct TrialRows {
    lines: std::io::Lines<std::io::BufReader<std::fs::File>>,
    header: Vec<String>,
    trial_col: usize,
    pending: Option<Vec<String>>,
    origin: String,
}

impl TrialRows {
    fn open(path: &Path) -> Result<Self> {
        use std::io::BufRead as _;
        let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
        let mut lines = std::io::BufReader::new(file).lines();
        let header: Vec<String> = lines.next().transpose()?.unwrap_or_default().split(',').map(String::from).collect();
        let trial_col = header.iter().position(|h| h == "trial").with_context(|| format!("{}: no trial column", path.display()))?;
        Ok(Self { lines, header, trial_col, pending: None, origin: path.display().to_string() })
    }

    fn trial_of(&self, row: &[String]) -> Result<u64> {
        let cell = row.get(self.trial_col).map(String::as_str).unwrap_or_default();
        cell.parse().with_context(|| format!("{}: trial '{cell}' is not an integer", self.origin))
    }

    /// The next trial and its rows.
    fn next_trial(&mut self) -> Result<Option<(u64, Table)>> {
        let split = |l: String| l.split(',').map(String::from).collect::<Vec<_>>();
        let first = match self.pending.take() {
            Some(r) => r,
            None => match self.lines.next() {
                Some(l) => split(l?),
                None => return Ok(None),
            },
        };
        let trial = self.trial_of(&first)?;
        let mut rows = vec![first];
        while let Some(l) = self.lines.next() {
            let r = split(l?);
            if self.trial_of(&r)? == trial {
                rows.push(r);
            } else {
                self.pending = Some(r);
                break;
            }
        }
        Ok(Some((trial, Table { header: self.header.clone(), rows })))
    }
}

fn num(row: &[String], i: usize) -> f64 {
    row.get(i).and_then(|c| c.parse().ok()).unwrap_or(f64::NAN)
}

fn f32x3(v: &nalgebra::Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn transform(p: &wqm_models::SE3) -> rerun::Transform3D {
    let q = p.quaternion_xyzw();
    rerun::Transform3D::from_translation_rotation(
        f32x3(&p.translation),
        rerun::Quaternion::from_xyzw([q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]),
    )
}

/// What a recording holds (for the command line and the tests).
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingSummary {
    /// Controllers recorded.
    pub controllers: Vec<String>,
    /// Logged steps per controller.
    pub steps: usize,
    /// First and last time, s.
    pub time_range_s: (f64, f64),
}

/// Writes the recording of trial `trial` of the comparison in `dir` to `out` (`.rrd`).
pub fn record(robot: &Robot, dir: &Path, trial: u64, out: &Path) -> Result<RecordingSummary> {
    let mut written = record_trials(robot, dir, trial..trial + 1, |_| out.to_path_buf())?;
    written.pop().with_context(|| format!("{} holds no states of trial {trial}", dir.join("states.csv").display()))
}

/// Writes the recordings of the trials in `trials` (to `out(trial)`), reading `states.csv` and
/// `steps.csv` once.
pub fn record_trials(
    robot: &Robot,
    dir: &Path,
    trials: std::ops::Range<u64>,
    out: impl Fn(u64) -> std::path::PathBuf,
) -> Result<Vec<RecordingSummary>> {
    let manifest: Manifest = {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a wqm compare manifest", path.display()))?
    };
    let states_path = dir.join("states.csv");
    if !states_path.exists() {
        bail!("{} is missing: run `wqm compare --record` (replays draw the logged states, they never re-simulate)", states_path.display());
    }
    let (lo, hi) = (manifest.trial_range.0 as u64, manifest.trial_range.1 as u64);
    if trials.start < lo || trials.end > hi || trials.is_empty() {
        bail!("trial {} is not in {} (trials {lo}..{hi})", trials.start.max(hi.min(trials.end)), dir.display());
    }
    let mut states = TrialRows::open(&states_path)?;
    let mut steps = if manifest.steps { Some(TrialRows::open(&dir.join("steps.csv"))?) } else { None };
    let mut step_chunk: Option<(u64, Table)> = None;
    let mut written = Vec::new();
    while let Some((trial, table)) = states.next_trial()? {
        if trial >= trials.end {
            break;
        }
        if trial < trials.start {
            continue;
        }
        // steps.csv is in the same trial order: advance it to this trial.
        if let Some(s) = steps.as_mut() {
            while step_chunk.as_ref().is_none_or(|(t, _)| *t < trial) {
                match s.next_trial()? {
                    Some(c) => step_chunk = Some(c),
                    None => break,
                }
            }
        }
        let step_table = step_chunk.as_ref().filter(|(t, _)| *t == trial).map(|(_, tab)| tab);
        written.push(write_recording(robot, &manifest, trial, &table, step_table, &out(trial))?);
    }
    Ok(written)
}

fn write_recording(
    robot: &Robot,
    manifest: &Manifest,
    trial: u64,
    states: &Table,
    steps: Option<&Table>,
    out: &Path,
) -> Result<RecordingSummary> {
    let rec = rerun::RecordingStreamBuilder::new("wqm_compare")
        .recording_name(format!("{} trial {trial}", manifest.scenario.name))
        .save(out)
        .with_context(|| format!("creating {}", out.display()))?;

    // The trial's ground, realised again from the manifest (the same draw the run made).
    let (base, ee, _) = stand_placements(robot)?;
    let realised = manifest.scenario.realise(robot, &base, &ee, manifest.seed, trial)?;
    log_terrain(&rec, &realised.terrain)?;

    let c_ctrl = states.col("controller")?;
    let c_t = states.col("t_s")?;
    let nq = robot.model.nq();
    let nj = robot.model.joints().len();
    let mut by_ctrl: BTreeMap<String, Vec<&Vec<String>>> = BTreeMap::new();
    let mut order = Vec::new();
    for r in &states.rows {
        if !by_ctrl.contains_key(&r[c_ctrl]) {
            order.push(r[c_ctrl].clone());
        }
        by_ctrl.entry(r[c_ctrl].clone()).or_default().push(r);
    }
    let first_q = states.col("base_x_m")?;
    let first_tau = first_q + nq;
    let first_fz = first_tau + nj;
    let mut data = Data::new(&robot.model);
    let mut q = DVector::zeros(nq);
    let shapes = robot.model.collisions();
    let mut summary = RecordingSummary { controllers: order.clone(), steps: 0, time_range_s: (f64::INFINITY, f64::NEG_INFINITY) };
    for name in &order {
        let rows = &by_ctrl[name];
        summary.steps = summary.steps.max(rows.len());
        for (i, s) in shapes.iter().enumerate() {
            let path = format!("{name}/robot/shape_{i}");
            match &s.geometry {
                Geometry::Box { size } => rec.log_static(
                    path,
                    &rerun::Boxes3D::from_sizes([[size[0] as f32, size[1] as f32, size[2] as f32]]),
                )?,
                Geometry::Cylinder { radius, length } => {
                    rec.log_static(path, &rerun::Cylinders3D::from_lengths_and_radii([*length as f32], [*radius as f32]))?
                }
                Geometry::Capsule { radius, length } => rec.log_static(
                    path,
                    // Rerun's capsule starts at the origin; the URDF's is centred.
                    &rerun::Capsules3D::from_lengths_and_radii([*length as f32], [*radius as f32])
                        .with_translations([[0.0, 0.0, -(*length as f32) / 2.0]]),
                )?,
                Geometry::Sphere { radius } => rec.log_static(path, &rerun::Ellipsoids3D::from_radii([*radius as f32]))?,
                Geometry::Mesh { .. } => {}
            }
        }
        let step_rows: Vec<&Vec<String>> =
            steps.map(|s| s.rows.iter().filter(|r| r.get(c_ctrl) == Some(name)).collect()).unwrap_or_default();
        let sc = |c: &str| steps.and_then(|s| s.col(c).ok());
        let (c_tx, c_ep, c_er, c_d) = (sc("target_x_m"), sc("ee_pos_err_m"), sc("ee_rot_err_rad"), sc("phase_d"));
        for (k, r) in rows.iter().enumerate() {
            let t = num(r, c_t);
            summary.time_range_s = (summary.time_range_s.0.min(t), summary.time_range_s.1.max(t));
            rec.set_duration_secs("sim_time", t);
            for i in 0..nq {
                q[i] = num(r, first_q + i);
            }
            wqm_models::forward_kinematics(&robot.model, &mut data, &q)?;
            wqm_models::update_frame_placements(&robot.model, &mut data);
            for (i, s) in shapes.iter().enumerate() {
                if !matches!(s.geometry, Geometry::Mesh { .. }) {
                    rec.log(format!("{name}/robot/shape_{i}"), &transform(&data.o_m_i[s.body].compose(&s.placement)))?;
                }
            }
            rec.log(format!("{name}/ee"), &transform(&data.o_m_f[robot.ids.ee_frame]).with_axis_length(0.1))?;
            let radius = robot.spec.wheel_radius_m;
            let (origins, vectors): (Vec<[f32; 3]>, Vec<[f32; 3]>) = robot
                .ids
                .wheel_centers
                .iter()
                .enumerate()
                .map(|(w, &f)| {
                    let c = data.o_m_f[f].translation;
                    let fz = num(r, first_fz + w);
                    ([c.x as f32, c.y as f32, (c.z - radius) as f32], [0.0, 0.0, (fz / FORCE_SCALE_N_PER_M) as f32])
                })
                .unzip();
            rec.log(format!("{name}/contacts"), &rerun::Arrows3D::from_vectors(vectors).with_origins(origins))?;
            for (j, joint) in robot.model.joints().iter().enumerate() {
                rec.log(format!("{name}/plots/tau/{}", joint.name), &rerun::Scalars::single(num(r, first_tau + j)))?;
            }
            if let Some(srow) = step_rows.get(k) {
                if let Some(c) = c_tx {
                    let target = nalgebra::Vector3::new(num(srow, c), num(srow, c + 1), num(srow, c + 2));
                    let qt = [num(srow, c + 3), num(srow, c + 4), num(srow, c + 5), num(srow, c + 6)];
                    rec.log(
                        format!("{name}/target"),
                        &rerun::Transform3D::from_translation_rotation(
                            f32x3(&target),
                            rerun::Quaternion::from_xyzw(qt.map(|x| x as f32)),
                        )
                        .with_axis_length(0.15),
                    )?;
                }
                for (c, label) in [(c_ep, "ee_pos_err_m"), (c_er, "ee_rot_err_rad"), (c_d, "phase_d")] {
                    if let Some(c) = c {
                        rec.log(format!("{name}/plots/{label}"), &rerun::Scalars::single(num(srow, c)))?;
                    }
                }
            }
        }
    }
    rec.flush_blocking()?;
    Ok(summary)
}

fn log_terrain(rec: &rerun::RecordingStream, terrain: &Terrain) -> Result<()> {
    match terrain.grid() {
        None => rec.log_static("world/terrain", &rerun::Boxes3D::from_centers_and_sizes([[0.0, 0.0, -0.05]], [[20.0, 20.0, 0.1]]))?,
        Some((n, size, h)) => {
            let coord = |i: usize| (-size / 2.0 + size * i as f64 / (n - 1) as f64) as f32;
            let vertices: Vec<[f32; 3]> = (0..n * n).map(|k| [coord(k / n), coord(k % n), h[k] as f32]).collect();
            let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
            for i in 0..n - 1 {
                for j in 0..n - 1 {
                    let a = (i * n + j) as u32;
                    let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
                    triangles.push([a, c, b]);
                    triangles.push([b, c, d]);
                }
            }
            rec.log_static("world/terrain", &rerun::Mesh3D::new(vertices).with_triangle_indices(triangles))?
        }
    }
    Ok(())
}

/// What rerun's own decoder finds in a recording: entity paths and the `sim_time` range.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedRecording {
    /// Every entity path with data (as rerun prints it, `/a/b`).
    pub entities: std::collections::BTreeSet<String>,
    /// First and last `sim_time`, s.
    pub time_range_s: Option<(f64, f64)>,
}

/// Reads a recording back with rerun's decoder (the check that a written file is what a viewer
/// will open).
pub fn read_back(path: &Path) -> Result<DecodedRecording> {
    use rerun::external::re_log_encoding::DecoderApp;
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut out = DecodedRecording { entities: Default::default(), time_range_s: None };
    for msg in DecoderApp::decode_eager(std::io::BufReader::new(file))? {
        if let rerun::log::LogMsg::ArrowMsg(_, arrow) = msg? {
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow)?;
            out.entities.insert(chunk.entity_path().to_string());
            for (name, column) in chunk.timelines() {
                if name.as_str() == "sim_time" {
                    let r = column.time_range();
                    let (a, b) = (r.min().as_i64() as f64 * 1e-9, r.max().as_i64() as f64 * 1e-9);
                    out.time_range_s = Some(match out.time_range_s {
                        Some((x, y)) => (x.min(a), y.max(b)),
                        None => (a, b),
                    });
                }
            }
        }
    }
    Ok(out)
}
