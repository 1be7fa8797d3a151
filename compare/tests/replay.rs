//! `wqm compare --record` and `wqm replay` write rerun recordings that rerun's own decoder reads
//! back with every controller's entities and the trial's time range. Needs the `viz` feature,
//! which the workspace test build enables (wqm-tests depends on wqm-compare with it), so the
//! README's test command runs this file.
#![cfg(feature = "viz")]

mod common;
use common::*;

use std::collections::BTreeSet;

use wqm_compare::replay::{read_back as decode_entities_and_time_range, DecodedRecording};


#[test]
fn a_recorded_trial_holds_every_controller_and_the_trials_time_range() {
    let dir = tmp("record");
    let scenario = dir.join("short.toml");
    let text = include_str!("../scenarios/fixed_points.toml")
        .replace("duration_s = 6.0", "duration_s = 0.5")
        .replace("hold_window_s = 2.0", "hold_window_s = 0.2");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join("out");
    let (ok, _, err) = wqm(&[
        "compare",
        "--scenario",
        &scenario.display().to_string(),
        "--controllers",
        "wqp,hqp",
        "--trials",
        "2",
        "--record",
        "--no-timing",
        "--out",
        &out.display().to_string(),
    ]);
    assert!(ok, "{err}");
    // states.csv: one row per logged step (0.5 s at 50 Hz = 25) per controller per trial.
    let states = std::fs::read_to_string(out.join("states.csv")).unwrap();
    assert_eq!(states.lines().count(), 1 + 25 * 2 * 2);
    assert!(states.lines().next().unwrap().contains("q_arm_j1_rad") && states.contains("fz_"));

    for trial in [0, 1] {
        let path = out.join("replay").join(format!("trial_{trial}.rrd"));
        let DecodedRecording { entities, time_range_s } = decode_entities_and_time_range(&path).unwrap();
        for c in ["wqp", "hqp"] {
            for e in ["robot/shape_0", "ee", "target", "contacts", "plots/ee_pos_err_m", "plots/phase_d", "plots/tau/arm_j1"] {
                let want = format!("/{c}/{e}");
                assert!(entities.contains(&want), "{want} missing from {entities:?}");
            }
        }
        assert!(entities.contains("/world/terrain"));
        let (t0, t1) = time_range_s.expect("a sim_time timeline");
        assert!((t0 - 0.02).abs() < 1e-9 && (t1 - 0.5).abs() < 1e-9, "{t0}..{t1}");
    }

    // `wqm replay` writes the same recording of a trial from the directory alone.
    let again = dir.join("again.rrd");
    let (ok, _, err) = wqm(&["replay", &out.display().to_string(), "--trial", "1", "--out", &again.display().to_string()]);
    assert!(ok && err.contains("2 controllers"), "{err}");
    let a = decode_entities_and_time_range(&again).unwrap();
    let b = decode_entities_and_time_range(&out.join("replay/trial_1.rrd")).unwrap();
    assert_eq!(a, b);
    let expected: BTreeSet<String> = a.entities.clone();
    assert!(expected.len() > 2 * 20, "{} entities", expected.len());

    // A trial outside the run, or a directory without states, is named.
    let (ok, _, err) = wqm(&["replay", &out.display().to_string(), "--trial", "7"]);
    assert!(!ok && err.contains("trial 7"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
