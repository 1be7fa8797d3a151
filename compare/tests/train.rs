//! `wqm train` end to end: a short run writes its files, resumes from its checkpoint, and the
//! actor it exports goes straight into `wqm compare` as a controller; bad input is named.

mod common;
use common::{tmp, wqm};

#[test]
fn wqm_train_writes_a_run_that_resumes_and_whose_actor_wqm_compare_runs() {
    let dir = tmp("train");
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    let (ok, _, err) = wqm(&["train", "--task", "reach", "--iterations", "2", "--envs", "4", "--seed", "3", "--out", out_s, "--no-timing", "--quiet"]);
    assert!(ok, "{err}");
    // The default is the seed's teacher-student scheme: the export is the student, two files.
    for f in ["settings.toml", "train_log.csv", "curves.svg", "checkpoint.json", "checkpoints/iter_00002.json", "actor.onnx", "estimator.onnx", "deploy.toml"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let log = std::fs::read_to_string(out.join("train_log.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(log.starts_with("iteration,env_steps,mean_reward,episode_return"));
    let svg = std::fs::read_to_string(out.join("curves.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("mean episode return"));

    let actor2 = std::fs::read(out.join("actor.onnx")).unwrap();

    // Resume to 3 iterations: the first two rows are kept as they were.
    let ck = out.join("checkpoint.json");
    let (ok, _, err) = wqm(&["train", "--resume", ck.to_str().unwrap(), "--iterations", "3", "--out", out_s, "--no-timing", "--quiet"]);
    assert!(ok, "{err}");
    let log3 = std::fs::read_to_string(out.join("train_log.csv")).unwrap();
    assert_eq!(log3.lines().count(), 4);
    assert!(log3.starts_with(&log), "resuming rewrote the earlier rows");
    assert_ne!(std::fs::read(out.join("actor.onnx")).unwrap(), actor2, "the third iteration did not move the actor");

    // A past checkpoint resumed with nothing left to run is exported as it was saved.
    let past = dir.join("past");
    let ck2 = out.join("checkpoints/iter_00002.json");
    let (ok, _, err) = wqm(&["train", "--resume", ck2.to_str().unwrap(), "--iterations", "2", "--out", past.to_str().unwrap(), "--no-timing", "--quiet"]);
    assert!(ok && err.contains("2 iterations"), "{err}");
    assert_eq!(std::fs::read(past.join("actor.onnx")).unwrap(), actor2, "the export of iteration 2 differs from the actor written then");
    for f in ["deploy.toml", "estimator.onnx", "checkpoint.json", "train_log.csv"] {
        assert!(past.join(f).is_file(), "{f} missing from the export");
    }
    assert_eq!(std::fs::read_to_string(past.join("train_log.csv")).unwrap(), log);

    // The exported actor is a controller of the comparison.
    let spec = format!("policy:{}+{}@{}", out.join("actor.onnx").display(), out.join("estimator.onnx").display(), out.join("deploy.toml").display());
    let cmp = dir.join("cmp");
    let (ok, stdout, err) = wqm(&["compare", "--controllers", &format!("wqp,{spec}"), "--trials", "1", "--out", cmp.to_str().unwrap(), "--no-timing"]);
    assert!(ok, "{err}");
    assert!(stdout.contains("actor") || stdout.contains("policy"), "{stdout}");
    let trials = std::fs::read_to_string(cmp.join("trials.csv")).unwrap();
    assert_eq!(trials.lines().count(), 3, "{trials}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wqm_train_names_bad_input() {
    let dir = tmp("train-bad");
    let (ok, _, err) = wqm(&["train", "--task", "swim", "--out", dir.to_str().unwrap()]);
    assert!(!ok && err.contains("--task swim: expected reach or arm_pose"), "{err}");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "envs = 4\nlearning_rate = 0.1\n").unwrap();
    let (ok, _, err) = wqm(&["train", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert!(!ok && err.contains("not valid training settings") && err.contains("learning_rate"), "{err}");
    std::fs::write(&cfg, "[env]\nfriction = [1.0, 0.5]\n").unwrap();
    let (ok, _, err) = wqm(&["train", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert!(!ok && err.contains("friction = [1, 0.5]"), "{err}");
    let (ok, _, err) = wqm(&["train", "--resume", dir.join("none.json").to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert!(!ok && err.contains("cannot read checkpoint"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
