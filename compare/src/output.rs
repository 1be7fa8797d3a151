//! The files of `wqm compare --out DIR`: `trials.csv`, `summary.csv`, `summary.md` (and
//! `steps.csv`, written row by row by the runner), and reading `trials.csv` back for `wqm merge`.
//!
//! Numbers are written with Rust's shortest round-trip formatting, so a value read back is the
//! value written, bit for bit; a missing value is an empty cell (pandas reads it as NaN).

use std::fmt::Write as _;

use anyhow::{bail, Context, Result};

use crate::metrics::{summarize, Summary, TrialSummary};
use crate::runner::clean_cell;

/// Columns of `trials.csv`.
pub const TRIAL_COLUMNS: &[&str] = &[
    "controller",
    "scenario",
    "trial",
    "seed",
    "success",
    "reached",
    "failure_reason",
    "failure_t_s",
    "duration_s",
    "ee_pos_err_m",
    "ee_rot_err_rad",
    "ee_rot_err_frob",
    "se3_dist",
    "avg_power_w",
    "avg_joint_acc_rad_s2",
    "nominal_dev_m",
    "time_to_reach_s",
    "qp_solve_mean_us",
    "qp_solve_max_us",
    "fallback_steps",
    "control_steps",
    "rfm_return",
    "payload_kg",
    "friction_factor",
    "pushes",
    "sim_wall_s",
    "ctrl_wall_s",
];

/// Columns of `summary.csv`.
pub const SUMMARY_COLUMNS: &[&str] = &[
    "controller",
    "scenario",
    "trials",
    "success_rate",
    "reached_rate",
    "ee_pos_err_m",
    "ee_pos_err_std_m",
    "ee_rot_err_rad",
    "ee_rot_err_std_rad",
    "ee_rot_err_frob",
    "se3_dist",
    "avg_power_w",
    "avg_joint_acc_rad_s2",
    "nominal_dev_m",
    "time_to_reach_s",
    "qp_solve_mean_us",
    "qp_solve_max_us",
    "fallback_steps",
    "rfm_return",
];

fn num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), num)
}

/// One row of a trials table, in the form that is written and read back.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialRow {
    /// Controller name.
    pub controller: String,
    /// Scenario name.
    pub scenario: String,
    /// Trial index.
    pub trial: u64,
    /// Base seed.
    pub seed: u64,
    /// Metrics.
    pub summary: TrialSummary,
    /// Time of the failure, s.
    pub failure_t_s: Option<f64>,
    /// Length of the trial, s (the scenario's `duration_s`, or longer with its `settle_s`).
    pub duration_s: f64,
    /// Payload, kg.
    pub payload_kg: f64,
    /// Ground friction factor.
    pub friction_factor: f64,
    /// Pushes.
    pub pushes: usize,
    /// Wall time in the simulator, s (None without timing).
    pub sim_wall_s: Option<f64>,
    /// Wall time in the controller, s.
    pub ctrl_wall_s: Option<f64>,
}

impl TrialRow {
    /// The CSV line (no line break).
    pub fn to_csv(&self) -> String {
        let s = &self.summary;
        let mut r = String::new();
        let _ = write!(
            r,
            "{},{},{},{},{},{},{},{},{}",
            self.controller,
            self.scenario,
            self.trial,
            self.seed,
            u8::from(s.success),
            u8::from(s.reached),
            s.failure_reason
                .as_deref()
                .map(clean_cell)
                .unwrap_or_default(),
            opt(self.failure_t_s),
            num(self.duration_s)
        );
        for x in [
            s.ee_pos_err_m,
            s.ee_rot_err_rad,
            s.ee_rot_err_frob,
            s.se3_dist,
            s.avg_power_w,
            s.avg_joint_acc_rad_s2,
            s.nominal_dev_m,
        ] {
            let _ = write!(r, ",{}", num(x));
        }
        let _ = write!(
            r,
            ",{},{},{},{},{},{},{},{},{},{},{}",
            opt(s.time_to_reach_s),
            opt(s.qp_solve_mean_us),
            opt(s.qp_solve_max_us),
            s.fallback_steps,
            s.control_steps,
            num(s.rfm_return),
            num(self.payload_kg),
            num(self.friction_factor),
            self.pushes,
            opt(self.sim_wall_s),
            opt(self.ctrl_wall_s)
        );
        r
    }

    /// Reads a line written by [`TrialRow::to_csv`]; `at` names it in errors.
    pub fn parse(line: &str, at: &str) -> Result<Self> {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != TRIAL_COLUMNS.len() {
            bail!(
                "{at}: {} cells, expected {} ({})",
                cells.len(),
                TRIAL_COLUMNS.len(),
                TRIAL_COLUMNS.join(",")
            );
        }
        let col = |name: &str| cells[TRIAL_COLUMNS.iter().position(|c| *c == name).unwrap_or(0)];
        let f = |name: &str| -> Result<f64> {
            let c = col(name);
            if c.is_empty() {
                Ok(f64::NAN)
            } else {
                c.parse()
                    .with_context(|| format!("{at}: column {name} = '{c}' is not a number"))
            }
        };
        let o = |name: &str| -> Result<Option<f64>> {
            if col(name).is_empty() {
                Ok(None)
            } else {
                f(name).map(Some)
            }
        };
        let u = |name: &str| -> Result<u64> {
            col(name)
                .parse()
                .with_context(|| format!("{at}: column {name} = '{}' is not an integer", col(name)))
        };
        let flag = |name: &str| -> Result<bool> {
            match col(name) {
                "0" => Ok(false),
                "1" => Ok(true),
                c => bail!("{at}: column {name} = '{c}', expected 0 or 1"),
            }
        };
        let reason = col("failure_reason");
        Ok(Self {
            controller: col("controller").to_string(),
            scenario: col("scenario").to_string(),
            trial: u("trial")?,
            seed: u("seed")?,
            summary: TrialSummary {
                success: flag("success")?,
                failure_reason: (!reason.is_empty()).then(|| reason.to_string()),
                reached: flag("reached")?,
                time_to_reach_s: o("time_to_reach_s")?,
                ee_pos_err_m: f("ee_pos_err_m")?,
                ee_rot_err_rad: f("ee_rot_err_rad")?,
                ee_rot_err_frob: f("ee_rot_err_frob")?,
                se3_dist: f("se3_dist")?,
                avg_power_w: f("avg_power_w")?,
                avg_joint_acc_rad_s2: f("avg_joint_acc_rad_s2")?,
                nominal_dev_m: f("nominal_dev_m")?,
                qp_solve_mean_us: o("qp_solve_mean_us")?,
                qp_solve_max_us: o("qp_solve_max_us")?,
                fallback_steps: u("fallback_steps")? as usize,
                control_steps: u("control_steps")? as usize,
                steps: 0,
                rfm_return: f("rfm_return")?,
            },
            failure_t_s: o("failure_t_s")?,
            duration_s: f("duration_s")?,
            payload_kg: f("payload_kg")?,
            friction_factor: f("friction_factor")?,
            pushes: u("pushes")? as usize,
            sim_wall_s: o("sim_wall_s")?,
            ctrl_wall_s: o("ctrl_wall_s")?,
        })
    }
}

/// Reads a `trials.csv` (header checked).
pub fn read_trials(text: &str, origin: &str) -> Result<Vec<TrialRow>> {
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != TRIAL_COLUMNS.join(",") {
        bail!(
            "{origin}: header is not the trials.csv header ({})",
            TRIAL_COLUMNS.join(",")
        );
    }
    lines
        .enumerate()
        .map(|(i, l)| TrialRow::parse(l, &format!("{origin} line {}", i + 2)))
        .collect()
}

/// The trials table.
pub fn trials_csv(rows: &[TrialRow]) -> String {
    let mut s = TRIAL_COLUMNS.join(",");
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_csv());
        s.push('\n');
    }
    s
}

/// Per controller, in order of first appearance: its summary.
pub fn summaries(rows: &[TrialRow]) -> Vec<(String, String, Summary)> {
    let mut names: Vec<(String, String)> = Vec::new();
    for r in rows {
        if !names.iter().any(|(c, _)| *c == r.controller) {
            names.push((r.controller.clone(), r.scenario.clone()));
        }
    }
    names
        .into_iter()
        .map(|(c, scen)| {
            let trials: Vec<TrialSummary> = rows
                .iter()
                .filter(|r| r.controller == c)
                .map(|r| r.summary.clone())
                .collect();
            (c, scen, summarize(&trials))
        })
        .collect()
}

/// `summary.csv`.
pub fn summary_csv(s: &[(String, String, Summary)]) -> String {
    let mut out = SUMMARY_COLUMNS.join(",");
    out.push('\n');
    for (c, scen, m) in s {
        let _ = write!(out, "{c},{scen},{}", m.trials);
        for x in [
            m.success_rate,
            m.reached_rate,
            m.ee_pos_err_m,
            m.ee_pos_err_std_m,
            m.ee_rot_err_rad,
            m.ee_rot_err_std_rad,
            m.ee_rot_err_frob,
            m.se3_dist,
            m.avg_power_w,
            m.avg_joint_acc_rad_s2,
            m.nominal_dev_m,
            m.time_to_reach_s,
        ] {
            let _ = write!(out, ",{}", num(x));
        }
        let _ = writeln!(
            out,
            ",{},{},{},{}",
            opt(m.qp_solve_mean_us),
            opt(m.qp_solve_max_us),
            m.fallback_steps,
            num(m.rfm_return)
        );
    }
    out
}

/// `summary.md`: the seed's Table I layout, rows = controllers, arrows = the better direction.
pub fn summary_md(scenario: &str, s: &[(String, String, Summary)]) -> String {
    let f = |x: f64, digits: usize| {
        if x.is_nan() {
            "-".to_string()
        } else {
            format!("{x:.digits$}")
        }
    };
    let mut out = format!(
        "Scenario `{scenario}`. Failed trials count toward the success rate only (the seed's rule); errors are means over each trial's hold window.\n\n"
    );
    out.push_str("| controller | trials | success (%) ↑ | reached (%) ↑ | d_p (m) ↓ | d_θ (rad) ↓ | ‖log(R*Rᵀ)‖_F ↓ | SE(3) ↓ | power (W) ↓ | joint acc (rad/s²) ↓ | nominal dev (m) ↓ | time to reach (s) ↓ | RFM return ↑ | QP solve mean / max (µs) ↓ |\n");
    out.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for (c, _, m) in s {
        let qp = match (m.qp_solve_mean_us, m.qp_solve_max_us) {
            (Some(a), Some(b)) => format!("{a:.0} / {b:.0}"),
            _ => "-".to_string(),
        };
        let _ = writeln!(
            out,
            "| {c} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {qp} |",
            m.trials,
            f(100.0 * m.success_rate, 1),
            f(100.0 * m.reached_rate, 1),
            f(m.ee_pos_err_m, 3),
            f(m.ee_rot_err_rad, 3),
            f(m.ee_rot_err_frob, 3),
            f(m.se3_dist, 3),
            f(m.avg_power_w, 1),
            f(m.avg_joint_acc_rad_s2, 1),
            f(m.nominal_dev_m, 3),
            f(m.time_to_reach_s, 2),
            f(m.rfm_return, 1),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::TrialMetrics;

    fn row(controller: &str, trial: u64, success: bool) -> TrialRow {
        let mut m = TrialMetrics::new(0.0, vec![]);
        m.record_control(Some(1.25e-4), false);
        if !success {
            m.fail("controller_fallback: solver; infeasible");
        }
        let mut s = m.finish();
        s.ee_pos_err_m = 0.1 + trial as f64 / 3.0;
        s.steps = 0;
        TrialRow {
            controller: controller.into(),
            scenario: "fixed_points".into(),
            trial,
            seed: 7,
            summary: s,
            failure_t_s: (!success).then_some(1.5),
            duration_s: 6.0 + trial as f64 / 7.0,
            payload_kg: 0.0,
            friction_factor: 1.0,
            pushes: 0,
            sim_wall_s: Some(0.123),
            ctrl_wall_s: None,
        }
    }

    #[test]
    fn a_trials_table_reads_back_bit_for_bit() {
        let rows = vec![
            row("hqp", 0, true),
            row("hqp", 1, false),
            row("wqp", 0, true),
        ];
        let text = trials_csv(&rows);
        assert!(text.starts_with("controller,scenario,trial,seed,success,reached,failure_reason,"));
        let back = read_trials(&text, "trials.csv").unwrap();
        // NaN != NaN: compare the written form, which is exact for every number.
        assert_eq!(trials_csv(&back), text);
        assert_eq!(
            back[1].summary.failure_reason.as_deref(),
            Some("controller_fallback: solver; infeasible")
        );
        assert_eq!(back[0].summary.ee_pos_err_m, rows[0].summary.ee_pos_err_m);
    }

    #[test]
    fn a_wrong_header_or_cell_is_named() {
        let err = read_trials("a,b\n", "x.csv").unwrap_err().to_string();
        assert!(err.contains("x.csv") && err.contains("header"), "{err}");
        let text = trials_csv(&[row("hqp", 0, true)]).replace(",1,", ",yes,");
        let err = read_trials(&text, "x.csv").unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("success"), "{err}");
    }

    #[test]
    fn summaries_keep_the_controller_order_and_apply_the_seeds_exclusion() {
        let rows = vec![
            row("wqp", 0, true),
            row("hqp", 0, true),
            row("wqp", 1, false),
        ];
        let s = summaries(&rows);
        assert_eq!(
            s.iter().map(|x| x.0.as_str()).collect::<Vec<_>>(),
            ["wqp", "hqp"]
        );
        assert_eq!(s[0].2.success_rate, 0.5);
        assert_eq!(s[0].2.ee_pos_err_m, 0.1);
        let csv = summary_csv(&s);
        assert_eq!(csv.lines().next().unwrap(), SUMMARY_COLUMNS.join(","));
        assert_eq!(csv.lines().count(), 3);
        let md = summary_md("fixed_points", &s);
        assert!(
            md.contains("| wqp | 2 | 50.0 |") && md.contains("success (%) ↑"),
            "{md}"
        );
    }
}
