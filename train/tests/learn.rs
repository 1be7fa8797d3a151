//! The trainer end to end: PPO learns the small arm-pose task, an exported actor reproduces the
//! trainer's actions through tract and runs behind the policy runner, a fixed seed reproduces a
//! run, and a checkpoint carries the networks.

use wqm_models::{Controller, EeCommand, Measurement, Robot};
use wqm_policy::{Contract, Network, PolicyController};
use wqm_train::env::{EnvSettings, Task};
use wqm_train::learner::NetworkSettings;
use wqm_train::{Env, TrainSettings, Trainer};

/// Steps `env` with `action` until its episode ends; the finished episode.
fn run_episode(env: &mut Env, action: &[f32]) -> wqm_train::env::EpisodeInfo {
    loop {
        if let Some(e) = env.step(action).unwrap().episode {
            return e;
        }
    }
}

fn small(task: Task, seed: u64) -> TrainSettings {
    let mut env = EnvSettings::nominal(task);
    env.episode_s = 1.0;
    TrainSettings {
        seed,
        envs: 8,
        steps_per_env: 16,
        iterations: 2,
        env,
        network: NetworkSettings { actor_hidden: vec![64, 32], critic_hidden: vec![64, 32], init_std: 1.0, latent_dim: 0, ..NetworkSettings::default() },
        ..TrainSettings::default()
    }
}

#[test]
fn the_arm_pose_task_pays_its_maximum_to_the_exact_constant_action() {
    let robot = Robot::wqm().unwrap();
    let settings = EnvSettings { episode_s: 2.0, ..EnvSettings::nominal(Task::ArmPose) };
    let contract = wqm_train::actor_contract(&robot).unwrap();
    let (scale, joint_map) = (contract.scale.clone(), contract.joint_map.clone());
    let mut env = Env::new(&robot, contract, settings.clone(), 3).unwrap();
    let mut action = vec![0.0f32; joint_map.len()];
    for (k, &j) in joint_map.iter().enumerate() {
        if let Some(a) = robot.ids.arm.iter().position(|&x| x == j) {
            action[k] = (settings.arm_pose_offset_rad[a] / scale[k]) as f32;
        }
    }
    let mut ret = 0.0;
    let episode = loop {
        let o = env.step(&action).unwrap();
        ret += o.reward;
        if let Some(e) = o.episode {
            break e;
        }
    };
    // 100 policy steps of at most 1 each; the PD needs a few steps to get there.
    assert_eq!(episode.length, 100);
    assert!(episode.success && !episode.failed, "{episode:?}");
    assert!(ret > 85.0 && (ret - episode.ret).abs() < 1e-9, "return {ret}");
    // The zero action (arm held at the stand pose) pays far less.
    let mut env = Env::new(&robot, wqm_train::actor_contract(&robot).unwrap(), settings, 3).unwrap();
    let zero = vec![0.0f32; joint_map.len()];
    let e0 = run_episode(&mut env, &zero);
    assert!(e0.ret < 40.0 && !e0.success, "{e0:?}");
}

/// The stated budget: 30 iterations of 32 environments x 24 policy steps (23 040 environment
/// steps, 2 s episodes, minibatches of 384, KL target 0.02), seed 0. The deterministic policy's
/// return (out of at most 100; the exact constant action gets 90) went from 27.1 to 73.8 here
/// (62.0 and, seed 1, 72.7 with other critic inputs); the test asks for more than 50 and a gain
/// of 25.
#[test]
fn ppo_learns_to_hold_the_arm_at_a_joint_pose_within_a_test_budget() {
    let robot = Robot::wqm().unwrap();
    let mut s = small(Task::ArmPose, 0);
    s.envs = 32;
    s.steps_per_env = 24;
    s.iterations = 30;
    s.env.episode_s = 2.0;
    s.ppo.minibatches = 2;
    s.ppo.desired_kl = 0.02;
    s.network.init_std = 0.5;
    let mut t = Trainer::new(&robot, s).unwrap();
    let (before, _) = t.evaluate().unwrap();
    for _ in 0..30 {
        let r = t.iterate().unwrap();
        assert!(r.kl.is_finite() && r.value_loss.is_finite() && r.learning_rate > 0.0, "{r:?}");
    }
    let (after, _) = t.evaluate().unwrap();
    println!("deterministic return before {before:.1}, after {after:.1} (of at most 100)");
    assert!(after > 50.0 && after > before + 25.0, "the return went from {before:.1} to {after:.1}");
    // The stochastic episodes improved too.
    let first = t.log.iter().find(|r| r.episodes > 0).unwrap().episode_return;
    let last = t.log.iter().rev().find(|r| r.episodes > 0).unwrap().episode_return;
    assert!(last > first + 10.0, "stochastic return {first:.1} -> {last:.1}");
}

#[test]
fn an_exported_actor_gives_the_trainers_actions_through_tract_and_runs_in_the_policy_runner() {
    let robot = Robot::wqm().unwrap();
    let mut t = Trainer::new(&robot, small(Task::Reach, 5)).unwrap();
    t.iterate().unwrap();
    t.iterate().unwrap();
    let e = t.export().unwrap();
    assert!(e.estimator.is_none());
    let deploy = e.deploy;
    let mut net = Network::from_bytes(&e.actor).unwrap();
    assert_eq!(net.inputs.len(), 1);
    assert_eq!(net.inputs[0].name, "obs");
    assert_eq!(net.outputs[0].name, "actions");
    let mut worst = 0.0f32;
    for i in 0..t.envs().len() {
        let obs = t.envs().envs()[i].observation().to_vec();
        let expected = t.act_mean(i);
        let got = net.run(&[&obs]).unwrap().swap_remove(0);
        assert_eq!(got.len(), 22);
        for (a, b) in got.iter().zip(&expected) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
    }
    assert!(worst < 1e-5, "tract and the trainer differ by {worst:e}");
    // The deploy TOML beside it and the copy in the metadata are the same contract, and the
    // runner takes the file as it is.
    let contract = Contract::from_toml(&deploy, "deploy.toml", &robot).unwrap();
    assert_eq!(contract.obs_dim, 93);
    assert_eq!(contract.config, t.contract().config);
    let mut ctrl = PolicyController::new("trained", &robot, contract, net, None).unwrap();
    let q = robot.pose_q("stand").unwrap();
    let v = nalgebra::DVector::zeros(robot.model.nv());
    let contact = [true; 4];
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let cmd = EeCommand { world_from_target: t.envs().envs()[0].target(), eps_ref: 1.0 };
    let mut tau = vec![0.0; 22];
    assert_eq!(ctrl.control(&m, &cmd, &mut tau), wqm_models::ControlStatus::Ok);
    assert!(tau.iter().all(|x| x.is_finite()));
}

#[test]
fn a_fixed_seed_reproduces_a_run_and_a_checkpoint_carries_the_networks() {
    let robot = Robot::wqm().unwrap();
    let run = |seed| {
        let mut t = Trainer::new(&robot, small(Task::Reach, seed)).unwrap();
        t.iterate().unwrap();
        t.iterate().unwrap();
        t
    };
    let (a, b, c) = (run(1), run(1), run(2));
    assert_eq!(a.log_csv(false), b.log_csv(false));
    assert_ne!(a.log_csv(false), c.log_csv(false));
    let (ea, eb) = (a.export().unwrap().actor, b.export().unwrap().actor);
    assert_eq!(ea, eb, "same seed, same exported bytes");
    // Through JSON and back: the resumed trainer exports the same actor and keeps the log.
    let json = serde_json::to_string(&a.checkpoint()).unwrap();
    let back: wqm_train::Checkpoint = serde_json::from_str(&json).unwrap();
    let resumed = Trainer::resume(&robot, back, None).unwrap();
    assert_eq!(resumed.export().unwrap().actor, ea);
    assert_eq!(resumed.iteration, 2);
    assert_eq!(resumed.log_csv(false), a.log_csv(false));
    let header = a.log_csv(false).lines().next().unwrap().to_string();
    assert_eq!(header, wqm_train::LOG_COLUMNS.join(","));
}

/// The seed's teacher-student scheme, small: the teacher's actor takes z from the privilege
/// encoder, the student's the estimator's z_hat from 10 frames of history; the export is the
/// student as two files (estimator `history -> z`, actor `obs, z -> actions`) that tract runs
/// to the trainer's actions, and that the runner loads as a two-file policy.
#[test]
fn a_teacher_student_run_exports_a_two_file_student_that_the_runner_loads() {
    let robot = Robot::wqm().unwrap();
    let mut s = small(Task::Reach, 7);
    s.network.latent_dim = 8;
    s.network.encoder_hidden = vec![16];
    s.network.estimator_hidden = vec![32];
    s.iterations = 3;
    s.student_from = Some(2);
    let mut t = Trainer::new(&robot, s).unwrap();
    let r1 = t.iterate().unwrap();
    assert_eq!(r1.student, 0);
    assert!(r1.estimator_loss > 0.0 && r1.estimator_loss.is_finite(), "{r1:?}");
    t.iterate().unwrap();
    let r3 = t.iterate().unwrap();
    assert_eq!(r3.student, 1);
    let e = t.export().unwrap();
    let est_bytes = e.estimator.clone().expect("a student has an estimator");
    let mut actor = Network::from_bytes(&e.actor).unwrap();
    let mut est = Network::from_bytes(&est_bytes).unwrap();
    assert_eq!(actor.inputs.iter().map(|i| (i.name.as_str(), i.features)).collect::<Vec<_>>(), vec![("obs", 93), ("z", 8)]);
    assert_eq!((est.inputs[0].name.as_str(), est.inputs[0].features, est.outputs[0].name.as_str()), ("history", 810, "z"));
    let mut worst = 0.0f32;
    for i in 0..t.envs().len() {
        let env = &t.envs().envs()[i];
        let (obs, hist) = (env.observation().to_vec(), env.io().history().to_vec());
        let expected = t.act_mean(i);
        let z = est.run(&[&hist]).unwrap().swap_remove(0);
        let got = actor.run(&[&obs, &z]).unwrap().swap_remove(0);
        for (a, b) in got.iter().zip(&expected) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
    }
    assert!(worst < 1e-5, "tract and the trainer differ by {worst:e}");
    let contract = Contract::from_toml(&e.deploy, "deploy.toml", &robot).unwrap();
    assert_eq!(contract.config.history_length, 10);
    PolicyController::new("student", &robot, contract, actor, Some(est)).unwrap();
    // The checkpoint carries encoder, estimator and the history normaliser.
    let back: wqm_train::Checkpoint = serde_json::from_str(&serde_json::to_string(&t.checkpoint()).unwrap()).unwrap();
    let resumed = Trainer::resume(&robot, back, None).unwrap();
    assert_eq!(resumed.export().unwrap().estimator.unwrap(), est_bytes);
}

#[test]
fn reward_scale_scales_every_reward_and_bad_settings_are_named() {
    let robot = Robot::wqm().unwrap();
    let contract = || wqm_train::actor_contract(&robot).unwrap();
    let run = |scale: f64| {
        let settings = EnvSettings { episode_s: 0.2, reward_scale: scale, ..EnvSettings::default() };
        let mut env = Env::new(&robot, contract(), settings, 9).unwrap();
        let a: Vec<f32> = (0..22).map(|k| 0.1 * (k as f32).sin()).collect();
        (0..10).map(|_| env.step(&a).unwrap().reward).collect::<Vec<f64>>()
    };
    let (one, small) = (run(1.0), run(0.02));
    for (a, b) in one.iter().zip(&small) {
        assert!((a * 0.02 - b).abs() <= 1e-12 * a.abs().max(1.0), "{a} {b}");
    }
    for (settings, needle) in [
        (EnvSettings { reward_scale: 0.0, ..EnvSettings::default() }, "reward_scale = 0"),
        (EnvSettings { friction: [1.0, 0.5], ..EnvSettings::default() }, "friction = [1, 0.5]"),
        (EnvSettings { target_rotation_rad: f64::NAN, ..EnvSettings::default() }, "target_rotation_rad"),
        (EnvSettings { arm_pose_offset_rad: vec![0.1], ..EnvSettings::default() }, "arm_pose_offset_rad has 1 entries, expected 6"),
    ] {
        let e = Env::new(&robot, contract(), settings, 1).unwrap_err();
        assert!(e.contains(needle), "{e}");
    }
}

/// `only_positive_rewards` clips each step's reward at zero and `termination_penalty` is added
/// on the step that fails, after the clip; the trajectory is the same (the reward does not act).
#[test]
fn positive_rewards_and_the_termination_penalty_shape_the_same_falling_episode() {
    let robot = Robot::wqm().unwrap();
    let contract = || wqm_train::actor_contract(&robot).unwrap();
    // The stand held for 2 s (the cumulative penalty grows: the target is not reached), then
    // every joint's target thrown far off: the robot falls.
    let action = |step: usize| if step < 100 { [0.0f32; 22] } else { [8.0f32; 22] };
    let run = |only_positive: bool, penalty: f64| {
        let settings = EnvSettings { episode_s: 6.0, only_positive_rewards: only_positive, termination_penalty: penalty, ..EnvSettings::nominal(Task::Reach) };
        let mut env = Env::new(&robot, contract(), settings, 3).unwrap();
        let mut steps = Vec::new();
        loop {
            let o = env.step(&action(steps.len())).unwrap();
            steps.push((o.reward, o.terminal));
            if let Some(e) = o.episode {
                return (steps, e);
            }
        }
    };
    let (plain, plain_episode) = run(false, 0.0);
    assert!(plain_episode.failed, "the test's action must make the robot fall: {plain_episode:?}");
    assert!(plain_episode.failure.is_some(), "a fall names the failure condition that ended it: {plain_episode:?}");
    assert!(plain.iter().any(|(r, _)| *r < 0.0), "some raw rewards are negative: {plain:?}");
    let (clipped, clipped_episode) = run(true, -50.0);
    assert_eq!(clipped.len(), plain.len(), "the same episode");
    for (k, ((r, terminal), (c, t))) in plain.iter().zip(&clipped).enumerate() {
        assert_eq!(terminal, t, "step {k}");
        let expected = r.max(0.0) + if *terminal { -50.0 } else { 0.0 };
        assert!((c - expected).abs() < 1e-12, "step {k}: raw {r}, shaped {c}, expected {expected}");
    }
    let sum: f64 = clipped.iter().map(|(r, _)| r).sum();
    assert!((clipped_episode.ret - sum).abs() < 1e-9, "the episode's return is the shaped one");
    // A time-out is not a failure: no penalty on the last step of a survived episode.
    let timed_out = |penalty: f64| {
        let settings = EnvSettings { episode_s: 0.1, termination_penalty: penalty, ..EnvSettings::nominal(Task::Reach) };
        let mut env = Env::new(&robot, contract(), settings, 3).unwrap();
        run_episode(&mut env, &[0.0f32; 22])
    };
    let (without, with) = (timed_out(0.0), timed_out(-50.0));
    assert!(!with.failed && with.length == 5, "{with:?}");
    assert_eq!(with.ret, without.ret, "the same return with and without the penalty");
    for (penalty, needle) in [(1.0, "termination_penalty = 1"), (f64::NEG_INFINITY, "termination_penalty = -inf")] {
        let settings = EnvSettings { termination_penalty: penalty, ..EnvSettings::default() };
        let err = Env::new(&robot, contract(), settings, 1).unwrap_err();
        assert!(err.contains(needle), "{err}");
    }
}

/// The terrain curriculum: an episode that ends at the target promotes the environment to the
/// next level (a rough height field), and the level is capped at the top.
#[test]
fn a_successful_episode_promotes_the_terrain_level() {
    let robot = Robot::wqm().unwrap();
    // A target at the EE of the stand pose, straight ahead: holding still gets within 4 cm and
    // 0.15 rad (the arm sags under its PD), so success is counted within 0.1 m and 0.3 rad here.
    let q = robot.pose_q("stand").unwrap();
    let mut data = wqm_models::Data::new(&robot.model);
    wqm_models::forward_kinematics(&robot.model, &mut data, &q).unwrap();
    wqm_models::update_frame_placements(&robot.model, &mut data);
    let (base, ee) = (data.o_m_f[robot.ids.base_frame], data.o_m_f[robot.ids.ee_frame]);
    let d = ee.translation - base.translation;
    let (dist, bearing) = ((d.x * d.x + d.y * d.y).sqrt(), d.y.atan2(d.x));
    assert!(bearing.abs() < 1e-6, "the stand EE is straight ahead");
    let mut settings = EnvSettings::nominal(Task::Reach);
    settings.episode_s = 0.4;
    settings.target_distance_m = [dist, dist];
    settings.target_bearing_rad = [0.0, 0.0];
    settings.target_height_m = [ee.translation.z, ee.translation.z];
    settings.target_rotation_rad = 0.0;
    settings.curriculum = wqm_train::env::Curriculum { levels: 3, max_amplitude_m: 0.02 };
    settings.success_position_m = 0.1;
    settings.success_angle_rad = 0.3;
    let mut env = Env::new(&robot, wqm_train::actor_contract(&robot).unwrap(), settings.clone(), 4).unwrap();
    assert_eq!(env.level(), 0);
    assert_eq!(env.terrain(), &wqm_sim::Terrain::Flat);
    let zero = vec![0.0f32; 22];
    let mut levels = Vec::new();
    let mut amplitudes = Vec::new();
    for _ in 0..3 {
        let e = run_episode(&mut env, &zero);
        assert!(e.success && !e.failed, "{e:?}");
        levels.push(env.level());
        amplitudes.push(match env.terrain() {
            wqm_sim::Terrain::Rough { amplitude_m, .. } => *amplitude_m,
            other => panic!("level {} on {other:?}", env.level()),
        });
    }
    assert_eq!(levels, vec![1, 2, 2]);
    assert_eq!(amplitudes, vec![0.01, 0.02, 0.02]);
    // At the seed's thresholds the same episodes are not successes: no promotion.
    let defaults = EnvSettings::default();
    let strict = EnvSettings { success_position_m: defaults.success_position_m, success_angle_rad: defaults.success_angle_rad, ..settings };
    let mut env = Env::new(&robot, wqm_train::actor_contract(&robot).unwrap(), strict, 4).unwrap();
    let e = run_episode(&mut env, &zero);
    assert!(!e.success && !e.failed && env.level() == 0, "{e:?}");
    assert_eq!(e.failure, None, "an episode that ran to its time limit names no failure");
}

#[test]
fn a_critic_warm_up_trains_the_critic_alone_then_ppo_moves_the_actor() {
    let robot = Robot::wqm().unwrap();
    let mut t = Trainer::new(&robot, TrainSettings { critic_warmup: 2, iterations: 3, ..small(Task::Reach, 6) }).unwrap();
    let (actor0, std0, critic0, obs_norm0, critic_norm0) = { let c = t.checkpoint(); (c.actor, c.log_std, c.critic, c.obs_normalizer, c.critic_normalizer) };
    let lr0 = t.learner.lr.lr;
    for _ in 0..2 {
        let row = t.iterate().unwrap();
        assert!(row.value_loss.is_finite(), "{row:?}");
    }
    let c = t.checkpoint();
    assert_eq!(c.actor, actor0, "the actor is untouched during the warm-up");
    assert_eq!(c.obs_normalizer, obs_norm0, "and so is its observation normaliser (exported with it)");
    assert_ne!(c.critic_normalizer, critic_norm0, "the critic's normaliser follows the rollouts");
    assert_eq!(c.log_std, std0);
    assert_ne!(c.critic, critic0, "the critic learned");
    assert_eq!(t.learner.lr.lr, lr0, "the KL schedule is left alone while the actor is frozen");
    let row = t.iterate().unwrap();
    assert!(row.kl > 0.0, "{row:?}");
    assert_ne!(t.checkpoint().actor, actor0, "PPO moves the actor after the warm-up");
    assert_ne!(t.checkpoint().obs_normalizer, c.obs_normalizer, "and the observation statistics move again");
    // `freeze_obs_normalizer` keeps them through PPO too.
    let mut t = Trainer::new(&robot, TrainSettings { freeze_obs_normalizer: true, iterations: 2, ..small(Task::Reach, 6) }).unwrap();
    let (norm0, own_actor0) = { let c = t.checkpoint(); (c.obs_normalizer, c.actor) };
    t.iterate().unwrap();
    let c = t.checkpoint();
    assert_eq!(c.obs_normalizer, norm0, "frozen");
    assert_ne!(c.actor, own_actor0, "while PPO moves the actor");
    let e = Trainer::new(&robot, TrainSettings { critic_warmup_lr: 0.0, ..small(Task::Reach, 6) }).unwrap_err().to_string();
    assert!(e.contains("critic_warmup_lr"), "{e}");
    let ppo = wqm_train::ppo::PpoSettings { learning_rate: 1e-4, min_learning_rate: 1e-3, ..Default::default() };
    let e = Trainer::new(&robot, TrainSettings { ppo, ..small(Task::Reach, 6) }).unwrap_err().to_string();
    assert!(e.contains("ppo.min_learning_rate = 0.001"), "{e}");
}

/// Far targets (the loco-mani cycle's): `far_target_fraction` of the episodes draw their target
/// at `far_target_distance_m`, the rest at `target_distance_m`; a share outside [0, 1] is
/// refused by name.
#[test]
fn a_share_of_the_episodes_draws_its_target_at_the_far_distances() {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let mut data = wqm_models::Data::new(&robot.model);
    wqm_models::forward_kinematics(&robot.model, &mut data, &q).unwrap();
    wqm_models::update_frame_placements(&robot.model, &mut data);
    let base = data.o_m_f[robot.ids.base_frame].translation;
    let distances = |fraction: f64| {
        let settings = EnvSettings { target_distance_m: [0.5, 0.6], far_target_fraction: fraction, far_target_distance_m: [3.0, 4.0], ..EnvSettings::nominal(Task::Reach) };
        let mut env = Env::new(&robot, wqm_train::actor_contract(&robot).unwrap(), settings, 7).unwrap();
        (0..200)
            .map(|_| {
                env.reset().unwrap();
                let p = env.target().translation;
                (p.x - base.x).hypot(p.y - base.y)
            })
            .collect::<Vec<f64>>()
    };
    for (fraction, lo, hi) in [(0.0, 0, 0), (1.0, 200, 200), (0.5, 80, 120)] {
        let d = distances(fraction);
        let far = d.iter().filter(|&&d| (3.0 - 1e-9..=4.0 + 1e-9).contains(&d)).count();
        let near = d.iter().filter(|&&d| (0.5 - 1e-9..=0.6 + 1e-9).contains(&d)).count();
        assert_eq!(far + near, 200, "fraction {fraction}: every target in one of the two ranges");
        assert!((lo..=hi).contains(&far), "fraction {fraction}: {far} of 200 far, expected {lo} to {hi}");
    }
    for fraction in [1.5, -0.1, f64::NAN] {
        let settings = EnvSettings { far_target_fraction: fraction, ..EnvSettings::default() };
        let err = Env::new(&robot, wqm_train::actor_contract(&robot).unwrap(), settings, 1).unwrap_err();
        assert!(err.contains("far_target_fraction") && err.contains("[0, 1]"), "{err}");
    }
}

/// `settle_s` lengthens an episode of `reach` until its reference has arrived and then
/// `settle_s` more, `max(episode_s, eps_0 / eps_speed + settle_s)`; the episode then times out
/// at that step, and without it at `episode_s`; a negative value is refused by name.
#[test]
fn settle_s_lengthens_an_episode_until_its_reference_has_arrived() {
    let robot = Robot::wqm().unwrap();
    let contract = wqm_train::actor_contract(&robot).unwrap();
    let period = contract.config.decimation as f64 * 0.002;
    let zero = vec![0.0f32; contract.joint_map.len()];
    let settings = |episode_s: f64, speed: f64, settle_s: Option<f64>| EnvSettings { episode_s, eps_speed: [speed, speed], settle_s, ..EnvSettings::nominal(Task::Reach) };
    // episode_s is one policy step and settle_s another: each episode is lengthened, to the
    // step at or after the reference's arrival plus the settle time, and times out there.
    let mut env = Env::new(&robot, contract.clone(), settings(period, 20.0, Some(period)), 5).unwrap();
    let mut lengthened = 0;
    for _ in 0..5 {
        let eps_0 = env.command().eps_ref;
        let expected = 1usize.max(((eps_0 / 20.0 + period) / period).ceil() as usize);
        assert_eq!(env.episode_steps(), expected, "eps_0 {eps_0}");
        lengthened += usize::from(expected > 1);
        let episode = run_episode(&mut env, &zero);
        assert!(!episode.failed, "{episode:?}");
        assert_eq!(episode.length, expected, "eps_0 {eps_0}");
    }
    assert_eq!(lengthened, 5, "every episode outlasts its one step");
    // Without settle_s the same episodes last episode_s.
    let mut env = Env::new(&robot, contract.clone(), settings(period, 20.0, None), 5).unwrap();
    assert_eq!((env.episode_steps(), run_episode(&mut env, &zero).length), (1, 1));
    // A reference that arrives well within episode_s leaves the episode as it was.
    let env = Env::new(&robot, contract.clone(), settings(10.0, 20.0, Some(1.0)), 5).unwrap();
    assert_eq!(env.episode_steps(), (10.0 / period).round() as usize);
    for bad in [-1.0, f64::NAN] {
        let e = Env::new(&robot, contract.clone(), settings(10.0, 1.0, Some(bad)), 5).unwrap_err();
        assert!(e.contains("settle_s") && e.contains(">= 0"), "{e}");
    }
}

/// The facing factor of `[env.rfm]` acts through the environment's own bearing of the target:
/// the same episode (the reward does not act) pays less manipulation reward for a target beside
/// the trunk with it, and the same for a target ahead, inside its dead zone.
#[test]
fn the_facing_factor_lowers_the_manipulation_reward_for_a_target_beside_the_trunk_only() {
    let robot = Robot::wqm().unwrap();
    let contract = || wqm_train::actor_contract(&robot).unwrap();
    let mani = |bearing: [f64; 2], face: Option<f64>| {
        let mut settings = EnvSettings { episode_s: 0.5, target_distance_m: [0.6, 0.6], target_bearing_rad: bearing, ..EnvSettings::nominal(Task::Reach) };
        settings.rfm.face_bearing_sq = face;
        let mut env = Env::new(&robot, contract(), settings, 5).unwrap();
        let e = run_episode(&mut env, &[0.0f32; 22]);
        assert!(!e.failed, "{e:?}");
        e.terms.mani
    };
    let (beside_off, beside_on) = (mani([1.5, 1.6], None), mani([1.5, 1.6], Some(0.5)));
    assert!(beside_on < beside_off, "beside: {beside_on} with the factor, {beside_off} without");
    let (ahead_off, ahead_on) = (mani([-0.2, 0.2], None), mani([-0.2, 0.2], Some(0.5)));
    assert_eq!(ahead_on, ahead_off, "a target ahead, inside the dead zone, costs nothing");
    let mut settings = EnvSettings::nominal(Task::Reach);
    settings.rfm.face_dead_zone_rad = -1.0;
    let err = Env::new(&robot, contract(), settings, 1).unwrap_err();
    assert!(err.contains("face_dead_zone_rad"), "{err}");
}

/// The support factor of `[env.rfm]` acts through the environment's own wheel loads from the
/// simulator: standing on the zero action, the smallest wheel's load is below the mean, so a
/// share of 1 charges every step and a share of 0 none (the same episode as without the factor).
#[test]
fn the_support_factor_charges_the_simulators_uneven_wheel_loads_beyond_its_share_only() {
    let robot = Robot::wqm().unwrap();
    let contract = || wqm_train::actor_contract(&robot).unwrap();
    let mani = |support: Option<(f64, f64)>| {
        let mut settings = EnvSettings { episode_s: 0.5, target_distance_m: [0.6, 0.6], target_bearing_rad: [-0.2, 0.2], ..EnvSettings::nominal(Task::Reach) };
        if let Some((sq, share)) = support {
            settings.rfm.support_load_sq = Some(sq);
            settings.rfm.support_load_share = share;
        }
        let mut env = Env::new(&robot, contract(), settings, 5).unwrap();
        let e = run_episode(&mut env, &[0.0f32; 22]);
        assert!(!e.failed, "{e:?}");
        e.terms.mani
    };
    let off = mani(None);
    assert_eq!(mani(Some((0.05, 0.0))), off, "a share of 0 charges nothing");
    let charged = mani(Some((0.05, 1.0)));
    assert!(charged < off, "the stand's uneven loads below a share of 1: {charged} against {off}");
    let mut settings = EnvSettings::nominal(Task::Reach);
    settings.rfm.support_load_share = 2.0;
    let err = Env::new(&robot, contract(), settings, 1).unwrap_err();
    assert!(err.contains("support_load_share"), "{err}");
}
