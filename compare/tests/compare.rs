//! `wqm compare` and `wqm merge` as a user runs them: identical files run to run and for any
//! `--jobs`, shards merged equal the unsharded run, the documented columns, metrics a notebook
//! recomputes from `steps.csv`, and bad input named.

mod common;
use common::*;

use std::path::Path;

/// The files whose bytes must not depend on the run (with `--no-timing`).
const OUTPUT_FILES: [&str; 6] = ["steps.csv", "trials.csv", "summary.csv", "summary.md", "ee_error.svg", "summary.svg"];

/// A one-second fixed-point scenario, so that the tests stay quick in the dev profile.
fn short_scenario(dir: &Path) -> String {
    let text = include_str!("../scenarios/fixed_points.toml")
        .replace("duration_s = 6.0", "duration_s = 1.0")
        .replace("hold_window_s = 2.0", "hold_window_s = 0.5")
        .replace("name = \"fixed_points\"", "name = \"short_points\"");
    let path = dir.join("short.toml");
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

fn compare(dir: &Path, scenario: &str, extra: &[&str]) {
    let out = dir.display().to_string();
    let mut args = vec![
        "compare",
        "--scenario",
        scenario,
        "--no-timing",
        "--out",
        &out,
    ];
    args.extend_from_slice(extra);
    let (ok, _, err) = wqm(&args);
    assert!(ok, "{err}");
}

#[test]
fn the_same_command_writes_the_same_bytes_for_any_jobs_and_shards_merge_to_the_whole_run() {
    let base = tmp("determinism");
    let scenario = short_scenario(&base);
    let (a, b, c) = (base.join("a"), base.join("b"), base.join("c"));
    let common = ["--controllers", "wqp,hqp", "--trials", "3", "--seed", "11"];
    compare(&a, &scenario, &[&common[..], &["--jobs", "2"]].concat());
    compare(&b, &scenario, &[&common[..], &["--jobs", "2"]].concat());
    compare(&c, &scenario, &[&common[..], &["--jobs", "1"]].concat());
    for f in OUTPUT_FILES {
        assert_eq!(
            read(&a, f),
            read(&b, f),
            "{f} differs between two identical runs"
        );
        assert_eq!(
            read(&a, f),
            read(&c, f),
            "{f} differs between --jobs 2 and --jobs 1"
        );
    }
    // Trial-major order, controllers in the order given.
    let trials = read(&a, "trials.csv");
    let order: Vec<String> = trials
        .lines()
        .skip(1)
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(","))
        .collect();
    assert_eq!(
        order,
        [
            "wqp,short_points,0",
            "hqp,short_points,0",
            "wqp,short_points,1",
            "hqp,short_points,1",
            "wqp,short_points,2",
            "hqp,short_points,2"
        ]
    );

    // Shards 2/2 then 1/2 (any order), merged.
    let (s1, s2, merged) = (base.join("s1"), base.join("s2"), base.join("merged"));
    compare(&s2, &scenario, &[&common[..], &["--shard", "2/2"]].concat());
    compare(&s1, &scenario, &[&common[..], &["--shard", "1/2"]].concat());
    assert_eq!(
        read(&s1, "trials.csv").lines().count(),
        1 + 2,
        "shard 1/2 of 3 trials holds trial 0 (x 2 controllers)"
    );
    let (ok, _, err) = wqm(&[
        "merge",
        &s2.display().to_string(),
        &s1.display().to_string(),
        "--out",
        &merged.display().to_string(),
    ]);
    assert!(ok, "{err}");
    for f in OUTPUT_FILES {
        assert_eq!(
            read(&a, f),
            read(&merged, f),
            "{f}: sharded and merged differs from unsharded"
        );
    }
    let svg = read(&a, "ee_error.svg");
    assert!(
        svg.starts_with("<svg") && svg.contains(">\nwqp\n<") && svg.contains("d_p (m)"),
        "the plot names its series and axes"
    );
    // A missing shard is named.
    let (ok, _, err) = wqm(&[
        "merge",
        &s2.display().to_string(),
        "--out",
        &base.join("bad").display().to_string(),
    ]);
    assert!(!ok && err.contains("missing"), "{err}");
    let manifest: serde_json::Value =
        serde_json::from_str(&read(&merged, "manifest.json")).unwrap();
    assert_eq!(manifest["trials"], 3);
    assert_eq!(manifest["merged_from"].as_array().unwrap().len(), 2);
    let _ = std::fs::remove_dir_all(&base);
}

/// Splits a CSV written by wqm (no quoting: cells never hold commas).
fn table(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    for r in &rows {
        assert_eq!(
            r.len(),
            header.len(),
            "a row has {} cells, the header {}",
            r.len(),
            header.len()
        );
    }
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("column {name} missing from {header:?}"))
}

#[test]
fn the_files_have_the_documented_columns_and_trials_follow_from_steps() {
    let dir = tmp("columns");
    let scenario = short_scenario(&dir);
    let out = dir.join("out");
    let out_s = out.display().to_string();
    let (ok, stdout, err) = wqm(&[
        "compare",
        "--scenario",
        &scenario,
        "--controllers",
        "wqp",
        "--trials",
        "2",
        "--out",
        &out_s,
    ]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("| wqp | 2 |"),
        "the summary table is printed: {stdout}"
    );
    let (th, trials) = table(&read(&out, "trials.csv"));
    for c in [
        "controller",
        "scenario",
        "trial",
        "seed",
        "success",
        "reached",
        "failure_reason",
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
    ] {
        col(&th, c);
    }
    assert_eq!(trials.len(), 2);
    let (sh, steps) = table(&read(&out, "steps.csv"));
    for c in [
        "t_s",
        "ee_qx",
        "ee_qw",
        "target_qx",
        "target_qw",
        "base_qw",
        "phase_d",
        "eps_ref",
        "power_w",
        "qp_solve_time_us",
        "status",
    ] {
        col(&sh, c);
    }
    // 1 s at 2 ms, a row every 10 steps: 50 rows per trial.
    assert_eq!(steps.len(), 2 * 50);
    let num = |r: &[String], h: &[String], c: &str| -> f64 {
        r[col(h, c)]
            .parse()
            .unwrap_or_else(|_| panic!("{c} = '{}'", r[col(h, c)]))
    };
    for t in &trials {
        assert_eq!(t[col(&th, "success")], "1", "{t:?}");
        let trial = &t[col(&th, "trial")];
        let rows: Vec<&Vec<String>> = steps
            .iter()
            .filter(|r| &r[col(&sh, "trial")] == trial)
            .collect();
        // The notebook's recomputation: errors averaged over the hold window (t >= 0.5 s),
        // power and nominal deviation over every row.
        let window: Vec<_> = rows.iter().filter(|r| num(r, &sh, "t_s") >= 0.5).collect();
        let mean = |rs: &[&&Vec<String>], c: &str| {
            rs.iter().map(|r| num(r, &sh, c)).sum::<f64>() / rs.len() as f64
        };
        let all: Vec<&&Vec<String>> = rows.iter().collect();
        for (trial_col, step_col, set) in [
            ("ee_pos_err_m", "ee_pos_err_m", &window),
            ("ee_rot_err_rad", "ee_rot_err_rad", &window),
            ("avg_power_w", "power_w", &all),
            ("nominal_dev_m", "nominal_dev_m", &all),
        ] {
            let (a, b) = (num(t, &th, trial_col), mean(set, step_col));
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "{trial_col}: trials.csv {a}, from steps.csv {b}"
            );
        }
        // The RFM return is the sum of the per-step rewards.
        let sum: f64 = rows.iter().map(|r| num(r, &sh, "rfm_reward")).sum();
        let ret = num(t, &th, "rfm_return");
        assert!((ret - sum).abs() <= 1e-9 * (1.0 + sum.abs()), "rfm_return {ret}, sum of rfm_reward {sum}");
        // Quaternions are unit and spelled out with qw >= 0.
        for r in &rows {
            let q: Vec<f64> = ["ee_qx", "ee_qy", "ee_qz", "ee_qw"]
                .iter()
                .map(|c| num(r, &sh, c))
                .collect();
            assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9 && q[3] >= 0.0);
        }
        // eps_ref falls at the scenario's speed from the first row on.
        let (e0, e1) = (num(rows[0], &sh, "eps_ref"), num(rows[1], &sh, "eps_ref"));
        assert!(
            e0 == 0.0 || (e0 - e1 - 0.5 * 0.02).abs() < 1e-12 || e1 == 0.0,
            "{e0} -> {e1}"
        );
    }
    let (mh, summary) = table(&read(&out, "summary.csv"));
    assert_eq!(summary.len(), 1);
    assert_eq!(summary[0][col(&mh, "success_rate")], "1");
    let manifest: serde_json::Value = serde_json::from_str(&read(&out, "manifest.json")).unwrap();
    assert_eq!(manifest["scenario"]["name"], "short_points");
    assert!(manifest["crates"]["clarabel"]
        .as_str()
        .unwrap()
        .starts_with("0.11"));
    assert!(manifest["wbc_settings"]
        .as_str()
        .unwrap()
        .contains("[solver]"));
    assert!(manifest["git_revision"].as_str().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trial_whose_reference_arrives_late_is_lengthened_so_its_hold_window_follows_the_arrival() {
    let dir = tmp("settle");
    // 1 s trials, hold window 0.5 s, reference at 1/s, settle 0.3 s: a trial whose eps_0
    // exceeds 0.2 lasts eps_0 + 0.8 s.
    let text = include_str!("../scenarios/fixed_points.toml")
        .replace("duration_s = 6.0", "duration_s = 1.0")
        .replace("hold_window_s = 2.0", "hold_window_s = 0.5\nsettle_s = 0.3")
        .replace("eps_speed = 0.5", "eps_speed = 1.0")
        .replace("name = \"fixed_points\"", "name = \"settling_points\"");
    let scenario = dir.join("settle.toml");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join("out");
    compare(&out, &scenario.display().to_string(), &["--controllers", "wqp", "--trials", "3"]);
    let (th, trials) = table(&read(&out, "trials.csv"));
    let (sh, steps) = table(&read(&out, "steps.csv"));
    let num = |r: &[String], c: usize| -> f64 { r[c].parse().unwrap_or_else(|_| panic!("'{}'", r[c])) };
    let mut lengthened = 0;
    for t in &trials {
        let trial = &t[col(&th, "trial")];
        let rows: Vec<&Vec<String>> = steps.iter().filter(|r| &r[col(&sh, "trial")] == trial).collect();
        let duration = num(t, col(&th, "duration_s"));
        // The first row is logged after 10 steps of 2 ms; its command was computed at 18 ms.
        let eps_0 = num(rows[0], col(&sh, "eps_ref")) + 0.018;
        let expected = (eps_0 + 0.3 + 0.5).max(1.0);
        assert!((duration - expected).abs() < 1e-9, "trial {trial}: duration_s {duration}, expected {expected}");
        lengthened += usize::from(duration > 1.0);
        // Steps of 2 ms to the end, a row every 10.
        assert_eq!(rows.len(), (duration / 0.002).round() as usize / 10, "trial {trial}: rows to the end");
        let window: Vec<_> = rows.iter().filter(|r| num(r, col(&sh, "t_s")) >= duration - 0.5 - 1e-9).collect();
        assert!(!window.is_empty());
        for r in &window {
            assert_eq!(num(r, col(&sh, "eps_ref")), 0.0, "trial {trial}: the reference arrived before the window");
        }
        let mean = window.iter().map(|r| num(r, col(&sh, "ee_pos_err_m"))).sum::<f64>() / window.len() as f64;
        let d_p = num(t, col(&th, "ee_pos_err_m"));
        assert!((d_p - mean).abs() <= 1e-9 * (1.0 + mean), "trial {trial}: d_p {d_p}, window mean {mean}");
    }
    assert!(lengthened > 0, "at least one of the trials is lengthened");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_scenarios_controllers_and_files_are_named_with_the_valid_choices() {
    let (ok, _, err) = wqm(&["compare", "--scenario", "fixed_point"]);
    assert!(
        !ok && err.contains("fixed_points")
            && err.contains("random_around")
            && err.contains("loco_mani"),
        "{err}"
    );
    let (ok, _, err) = wqm(&["compare", "--controllers", "hqp,mpc"]);
    assert!(
        !ok && err.contains("'mpc'") && err.contains("wqp") && err.contains("rfm") && err.contains("policy:FILE.onnx"),
        "{err}"
    );
    let (ok, _, err) = wqm(&["compare", "--controllers", "policy:missing.onnx"]);
    assert!(!ok && err.contains("missing.onnx"), "{err}");
    let (ok, _, err) = wqm(&["compare", "--controllers", "wqp,wqp"]);
    assert!(!ok && err.contains("twice"), "{err}");
    let (ok, _, err) = wqm(&["compare", "--shard", "3/2"]);
    assert!(!ok && err.contains("K/N"), "{err}");
    let dir = tmp("badkey");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        include_str!("../scenarios/fixed_points.toml").replace("eps_speed", "eps_sped"),
    )
    .unwrap();
    let (ok, _, err) = wqm(&["compare", "--scenario", &bad.display().to_string()]);
    assert!(!ok && err.contains("eps_sped"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_controller_that_faults_mid_trial_is_that_trials_failure_and_the_run_goes_on() {
    let dir = tmp("fault");
    let scenario = short_scenario(&dir);
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/../policy/tests/fixtures");
    // An actor that outputs NaN, with the seed's contract; and the weighted QP beside it.
    let spec = format!("wqp,policy:{fixtures}/nan_actor.onnx@{fixtures}/seed_student.toml");
    let out = dir.join("out");
    let (ok, _, err) = wqm(&[
        "compare",
        "--scenario",
        &scenario,
        "--controllers",
        &spec,
        "--trials",
        "2",
        "--no-steps",
        "--out",
        &out.display().to_string(),
    ]);
    assert!(ok, "{err}");
    let (h, rows) = table(&read(&out, "trials.csv"));
    assert_eq!(rows.len(), 4);
    for r in &rows {
        let (name, success, reason) = (
            &r[col(&h, "controller")],
            &r[col(&h, "success")],
            &r[col(&h, "failure_reason")],
        );
        if name == "nan_actor" {
            assert_eq!(success, "0");
            assert!(reason.starts_with("controller_fallback"), "{reason}");
        } else {
            assert_eq!((success.as_str(), reason.as_str()), ("1", ""));
        }
    }
    assert!(!out.join("steps.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scenarios_list_and_show_describe_the_library() {
    let (ok, out, err) = wqm(&["scenarios", "list"]);
    assert!(ok, "{err}");
    for name in [
        "fixed_points",
        "spatial_circle",
        "random_around",
        "loco_mani",
        "rough_terrain",
        "disturbed",
    ] {
        assert!(out.contains(name), "{name} missing from {out}");
    }
    assert!(
        out.contains("1000"),
        "random_around runs 1000 trials by default: {out}"
    );
    let (ok, out, _) = wqm(&["scenarios", "show", "loco_mani"]);
    assert!(ok && out.contains("kind = \"loco_mani\""), "{out}");
}

#[test]
fn qp_controllers_can_run_below_the_physics_rate_and_policies_keep_theirs() {
    use wqm_compare::runner::{run_trial, stand_placements, ControllerSpec, RunOptions};
    use wqm_compare::scenario::Scenario;
    let robot = wqm_models::Robot::wqm().unwrap();
    let text = Scenario::builtin_text("fixed_points")
        .unwrap()
        .replace("duration_s = 6.0", "duration_s = 0.2")
        .replace("hold_window_s = 2.0", "hold_window_s = 0.1");
    let scenario = Scenario::from_toml(&text, "short").unwrap();
    let (base, ee, _) = stand_placements(&robot).unwrap();
    let trial = scenario.realise(&robot, &base, &ee, 0, 0).unwrap();
    let opts = RunOptions { wbc_decimation: 5, ..RunOptions::default() };
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/../policy/tests/fixtures");
    let policy = format!("policy:{fixtures}/seed_student.onnx@{fixtures}/seed_student.toml");
    for (spec, calls) in [("wqp", 100 / 5), (policy.as_str(), 100)] {
        let spec = ControllerSpec::parse(spec).unwrap();
        let out = run_trial(&robot, &scenario, &trial, &spec, &opts).unwrap();
        assert!(out.row.summary.success, "{:?}", out.row.summary.failure_reason);
        assert_eq!(out.row.summary.control_steps, calls, "{}", spec.name());
        // Logged rows stay at 50 Hz whatever the control rate: 0.2 s -> 10 rows.
        assert_eq!(out.steps_csv.lines().count(), 10);
    }
}

#[test]
fn the_bundled_rfm_policy_runs_by_name_and_is_part_of_the_default_comparison() {
    let dir = tmp("rfm_default");
    let scenario = short_scenario(&dir);
    let out = dir.join("out");
    // The default controller list: every bundled controller, the policy included.
    compare(&out, &scenario, &["--trials", "1", "--no-steps"]);
    let trials = read(&out, "trials.csv");
    for c in ["hqp", "wqp", "rfm"] {
        assert!(trials.lines().any(|l| l.starts_with(&format!("{c},"))), "{c} missing:\n{trials}");
    }
    let manifest = read(&out, "manifest.json");
    assert!(manifest.contains("\"rfm\""), "{manifest}");
    // By name, alone, with its embedded files (no path needed).
    let solo = dir.join("solo");
    compare(&solo, &scenario, &["--trials", "1", "--no-steps", "--controllers", "rfm"]);
    let solo_trials = read(&solo, "trials.csv");
    let row = |t: &str| t.lines().find(|l| l.starts_with("rfm,")).map(str::to_string);
    assert_eq!(row(&trials), row(&solo_trials), "the same trial alone or beside the QPs");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--states` writes `states.csv` in any build (the recording alone needs `viz`): one row per
/// logged step per controller per trial, the joints named, and no `replay/` folder.
#[test]
fn states_writes_the_joint_states_without_a_recording() {
    let dir = tmp("states");
    let scenario = short_scenario(&dir);
    let out = dir.join("out");
    compare(&out, &scenario, &["--controllers", "wqp", "--trials", "2", "--states"]);
    let states = read(&out, "states.csv");
    // 1 s at 50 Hz = 50 logged steps, one controller, two trials.
    assert_eq!(states.lines().count(), 1 + 50 * 2);
    let header = states.lines().next().unwrap();
    assert!(header.contains("q_arm_j1_rad") && header.contains("tau_arm_j1_nm") && header.contains("fz_"), "{header}");
    assert!(!out.join("replay").exists(), "no recording without --record");
    let _ = std::fs::remove_dir_all(&dir);
}
