//! The imitation warm start: the expert's labels are the exact inverse of the policy's PD, the
//! settings are checked by name, and DAgger fits the expert on its own and the policy's states.

mod common;

use wqm_models::{Measurement, Robot};
use wqm_train::imitate::{Expert, Imitation, ImitationSettings};
use wqm_train::{Env, TrainSettings, Trainer};

#[test]
fn a_label_through_the_policys_pd_gives_the_experts_torques() {
    let robot = Robot::wqm().unwrap();
    let (contract, env, mut expert) = common::moving_env(&robot);
    let n = contract.joint_map.len();
    let mut label = vec![0.0f32; n];
    assert!(expert.label(&env, &contract, 0.02, &mut label), "the expert solved");
    let tau_expert = expert.torques().to_vec();
    // The runner's own PD on the label, at the same state.
    let mut io = wqm_policy::PolicyIo::new(&robot, contract.clone());
    io.apply_action(&label).unwrap();
    let mut tau_pd = vec![0.0; n];
    env.with_measurement(|m: &Measurement<'_>, _| io.torques(m, false, None, &mut tau_pd));
    let moving = env.with_measurement(|m, _| m.v.rows(6, n).amax());
    assert!(moving > 1e-3, "the joints move ({moving})");
    for j in 0..n {
        // f32 actions: a relative error of ~1e-7 times Kp s in torque.
        let tol = 1e-3 * (1.0 + tau_expert[j].abs());
        assert!((tau_pd[j] - tau_expert[j]).abs() < tol, "joint {j}: PD {} vs expert {}", tau_pd[j], tau_expert[j]);
    }
    assert!(tau_expert.iter().any(|t| t.abs() > 1.0), "a non-trivial torque: {tau_expert:?}");
}

#[test]
fn imitation_settings_are_checked_by_name_and_beta_decays_linearly() {
    let s = ImitationSettings { beta_start: 1.0, beta_end: 0.0, beta_rounds: 4, ..ImitationSettings::default() };
    let b: Vec<f64> = (0..6).map(|r| s.beta(r)).collect();
    assert_eq!(b, vec![1.0, 0.75, 0.5, 0.25, 0.0, 0.0]);
    let bad = ImitationSettings { beta_end: 1.5, ..ImitationSettings::default() };
    let e = bad.validate().unwrap_err();
    assert!(e.contains("beta_end") && e.contains("[0, 1]"), "{e}");
    let bad = ImitationSettings { rounds: 1, minibatch: 0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("minibatch"));
    let bad = ImitationSettings { std_after: 0.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("std_after"));
    // A student with a latent cannot be cloned from the observation alone: said so.
    let robot = Robot::wqm().unwrap();
    let mut settings = small(0);
    settings.network.latent_dim = 8;
    let mut t = Trainer::new(&robot, settings.clone()).unwrap();
    let e = Imitation::new(&robot, &mut t, settings.imitation.clone()).unwrap_err().to_string();
    assert!(e.contains("latent_dim = 0"), "{e}");
    // The PD gain factors are checked too.
    let e = Trainer::new(&robot, TrainSettings { kd_scale: 0.0, ..small(0) }).unwrap_err().to_string();
    assert!(e.contains("kd_scale"), "{e}");
}

#[test]
fn the_legs_damping_factor_sets_the_legs_alone_and_is_checked() {
    let robot = Robot::wqm().unwrap();
    let base = small(0);
    let scaled = TrainSettings { kp_scale: 0.5, kd_scale: 0.1, ..base.clone() };
    let legs = TrainSettings { leg_kd_scale: Some(2.0), ..scaled.clone() };
    let (a, b) = (Trainer::new(&robot, scaled).unwrap(), Trainer::new(&robot, legs).unwrap());
    let seed = wqm_train::trainer::actor_contract(&robot).unwrap();
    let (ca, cb) = (&a.contract().config, &b.contract().config);
    let mut seen = [0; 3];
    for k in 0..seed.config.kd.len() {
        let j = seed.joint_map[k];
        let (kd0, kp0) = (seed.config.kd[k], seed.config.kp[k]);
        let (kd, kda) = (cb.kd[k], ca.kd[k]);
        // The legs' factor leaves every stiffness as kp_scale set it.
        assert_eq!(ca.kp[k], cb.kp[k], "joint {k}: the stiffness changed with the legs' damping");
        if seed.is_wheel[k] {
            seen[0] += 1;
            assert_eq!((kd, kda, cb.kp[k]), (kd0, kd0, kp0), "wheel {k} keeps the robot's gains");
        } else if robot.ids.leg.contains(&j) {
            seen[1] += 1;
            assert!((kd - 2.0 * kd0).abs() < 1e-12 && (kda - 0.1 * kd0).abs() < 1e-12, "leg {k}: {kd}, {kda}, robot {kd0}");
        } else {
            seen[2] += 1;
            assert!(robot.ids.arm.contains(&j), "joint {k} is a leg, wheel or arm joint");
            assert!((kd - 0.1 * kd0).abs() < 1e-12 && kd == kda, "arm {k} keeps kd_scale: {kd}, {kda}, robot {kd0}");
        }
    }
    assert_eq!(seen, [4, 12, 6], "wheels, legs, arm");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = Trainer::new(&robot, TrainSettings { leg_kd_scale: Some(bad), ..base.clone() }).unwrap_err().to_string();
        assert!(e.contains("leg_kd_scale") && e.contains("positive"), "{bad}: {e}");
    }
}

fn small(seed: u64) -> TrainSettings {
    common::small_imitation(seed)
}

/// A trainer and its imitation phase, from `settings`.
fn start(robot: &Robot, settings: &TrainSettings) -> (Trainer, Imitation) {
    let mut t = Trainer::new(robot, settings.clone()).unwrap();
    let im = Imitation::new(robot, &mut t, settings.imitation.clone()).unwrap();
    (t, im)
}

#[test]
fn dagger_fits_the_expert_and_a_fixed_seed_repeats_the_run() {
    let robot = Robot::wqm().unwrap();
    let run = |seed: u64| {
        let settings = small(seed);
        let (mut t, mut im) = start(&robot, &settings);
        let rows: Vec<_> = (0..settings.imitation.rounds).map(|_| im.round(&mut t).unwrap()).collect();
        im.finish(&mut t).unwrap();
        (rows, t.export().unwrap().actor, t)
    };
    let (rows, actor, t) = run(3);
    assert_eq!(rows.len(), 8);
    assert_eq!(rows.last().unwrap().samples, 8 * 4 * 15);
    assert_eq!(rows[0].beta, 1.0);
    assert_eq!(rows[7].beta, 0.0);
    // On states it has not seen (a held-out episode acted by the expert, from another seed),
    // the trained actor predicts the expert far better than the same network untrained. (The
    // per-round fresh-state loss is measured on 60 states of whatever phase the episodes are
    // in and swings by a factor of 4 between rounds, too noisy to assert on.)
    let settings = small(3);
    let contract = t.contract().clone();
    let mut env = Env::new(&robot, contract.clone(), settings.env.clone(), 99).unwrap();
    let im = &settings.imitation;
    let mut expert = Expert::new(&robot, im.expert, im.expert_wbc.clone(), im.lookahead).unwrap();
    expert.reset(&env);
    let (mut obs, mut labels) = (Vec::new(), Vec::new());
    let mut label = vec![0.0f32; 22];
    for _ in 0..60 {
        expert.label(&env, &contract, 0.02, &mut label);
        obs.extend_from_slice(env.observation());
        labels.extend_from_slice(&label);
        if env.step(&label).unwrap().episode.is_some() {
            expert.reset(&env);
        }
    }
    let weights = wqm_train::imitate::loss_weights(&contract, im.loss);
    let held_out_loss = |t: &mut Trainer| {
        let x = t.normalize_obs(&obs, false);
        let mu = t.learner.actor_mean(&x, &[], &[], 60);
        mu.iter().zip(&labels).enumerate().map(|(i, (a, b))| ((a - b) * weights[i % 22]) as f64).map(|e| e * e).sum::<f64>() / labels.len() as f64
    };
    let mut t = t;
    let trained = held_out_loss(&mut t);
    let untrained = held_out_loss(&mut Trainer::new(&robot, settings.clone()).unwrap());
    assert!(trained < 0.5 * untrained, "held-out loss: trained {trained}, untrained {untrained}");
    assert!(rows[7].train_loss < rows[0].train_loss, "{rows:?}");
    // PPO would start from the cloned actor with the configured std.
    let std = t.learner.model.log_std.val().exp().into_data().to_vec::<f32>().unwrap();
    assert!(std.iter().all(|s| (s - 0.2).abs() < 1e-6), "{std:?}");
    let (rows2, actor2, _) = run(3);
    let strip = |r: &[wqm_train::imitate::ImitationRow]| r.iter().map(|x| x.to_csv(false)).collect::<Vec<_>>();
    assert_eq!(strip(&rows), strip(&rows2));
    assert_eq!(actor, actor2, "same seed, same exported bytes");
}

#[test]
fn an_extra_observation_term_is_appended_to_the_contract_and_observed() {
    let robot = Robot::wqm().unwrap();
    let plain = Trainer::new(&robot, small(0)).unwrap();
    let settings = TrainSettings { observation_extra: vec![wqm_policy::ObsKind::BaseLinVel], ..small(0) };
    let mut t = Trainer::new(&robot, settings).unwrap();
    assert_eq!(t.contract().obs_dim, plain.contract().obs_dim + 3);
    let deploy = t.export().unwrap().deploy;
    assert!(deploy.contains("base_lin_vel"), "{deploy}");
    // Move the robot, then the last three entries are the base velocity in the base frame.
    let n = t.contract().joint_map.len();
    let mut action = vec![0.0f32; n];
    for (k, w) in t.contract().is_wheel.clone().iter().enumerate() {
        if *w {
            action[k] = 0.8;
        }
    }
    let env = &mut t.envs_mut().envs_mut()[0];
    for _ in 0..10 {
        env.step(&action).unwrap();
    }
    let v = env.with_measurement(|m, _| [m.v[0], m.v[1], m.v[2]]);
    let obs = env.observation();
    let tail = &obs[obs.len() - 3..];
    assert!(v[0].abs() > 0.05, "the robot drives: {v:?}");
    for k in 0..3 {
        assert!((tail[k] as f64 - v[k]).abs() < 1e-6, "{tail:?} vs {v:?}");
    }
    let twice = TrainSettings { observation_extra: vec![wqm_policy::ObsKind::BaseAngVel], ..small(0) };
    let e = Trainer::new(&robot, twice).unwrap_err().to_string();
    assert!(e.contains("already in the observation"), "{e}");
}

#[test]
fn an_observation_term_can_be_taken_out_of_the_contract() {
    let robot = Robot::wqm().unwrap();
    let plain = Trainer::new(&robot, small(0)).unwrap();
    let n = plain.contract().joint_map.len();
    let settings = TrainSettings { observation_remove: vec![wqm_policy::ObsKind::LastAction], observation_extra: vec![wqm_policy::ObsKind::BaseLinVel], ..small(0) };
    let mut t = Trainer::new(&robot, settings).unwrap();
    assert_eq!(t.contract().obs_dim, plain.contract().obs_dim - n + 3);
    let deploy = t.export().unwrap().deploy;
    assert!(!deploy.contains("last_action"), "{deploy}");
    assert!(deploy.contains("base_lin_vel"), "{deploy}");
    let od = t.contract().obs_dim;
    assert_eq!(t.envs_mut().envs_mut()[0].observation().len(), od);
    let absent = TrainSettings { observation_remove: vec![wqm_policy::ObsKind::EeTargetError], ..small(0) };
    let e = Trainer::new(&robot, absent).unwrap_err().to_string();
    assert!(e.contains("not in the observation"), "{e}");
    let both = TrainSettings { observation_remove: vec![wqm_policy::ObsKind::BaseAngVel], observation_extra: vec![wqm_policy::ObsKind::BaseAngVel], ..small(0) };
    let e = Trainer::new(&robot, both).unwrap_err().to_string();
    assert!(e.contains("observation_extra"), "{e}");
}

#[test]
fn the_command_horizon_reaches_the_training_contract_and_the_exported_deploy_file() {
    let robot = Robot::wqm().unwrap();
    let t = Trainer::new(&robot, TrainSettings { command_horizon_m: Some(1.5), ..small(0) }).unwrap();
    assert_eq!(t.contract().config.command_horizon_m, Some(1.5));
    let deploy = t.export().unwrap().deploy;
    let back = wqm_policy::Contract::from_toml(&deploy, "exported deploy.toml", &robot).unwrap();
    assert_eq!(back.config.command_horizon_m, Some(1.5), "{deploy}");
    assert_eq!(Trainer::new(&robot, small(0)).unwrap().contract().config.command_horizon_m, None);
    let e = Trainer::new(&robot, TrainSettings { command_horizon_m: Some(-1.0), ..small(0) }).unwrap_err().to_string();
    assert!(e.contains("command_horizon_m"), "{e}");
}

#[test]
fn the_tilt_limit_ends_imitation_episodes_as_failures() {
    let robot = Robot::wqm().unwrap();
    // The tilt agrees with the base orientation's rotation matrix, on a moving robot.
    let mut t = Trainer::new(&robot, small(0)).unwrap();
    let n = t.contract().joint_map.len();
    let env = &mut t.envs_mut().envs_mut()[0];
    let mut action = vec![0.3f32; n];
    action[0] = -0.5;
    let mut seen = 0.0f64;
    for _ in 0..15 {
        if env.step(&action).unwrap().episode.is_some() {
            break;
        }
        let expected = env.with_measurement(|m, _| {
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(m.q[6], m.q[3], m.q[4], m.q[5]));
            (q * nalgebra::Vector3::z()).z.clamp(-1.0, 1.0).acos()
        });
        let tilt = env.trunk_tilt_rad();
        assert!((tilt - expected).abs() < 1e-9, "tilt {tilt} vs {expected}");
        seen = seen.max(tilt);
    }
    assert!(seen > 1e-4, "the trunk tilted ({seen} rad)");
    // An aborted episode is a failure, and the next one starts from the stand pose.
    let info = env.abort_episode().unwrap();
    assert!(info.failed && !info.success && info.failure.is_none(), "an abort is a failure with no seed condition: {info:?}");
    assert!(env.trunk_tilt_rad() < 1e-6, "a fresh episode stands upright ({})", env.trunk_tilt_rad());

    // A limit no state keeps: every episode ends after one step, as a failure.
    let mut settings = small(1);
    settings.imitation = ImitationSettings { max_tilt_rad: 1e-12, solved_labels_only: true, ..settings.imitation.clone() };
    let (mut t, mut im) = start(&robot, &settings);
    let row = im.round(&mut t).unwrap();
    assert_eq!(row.policy_episodes + row.expert_episodes, 4 * 15, "{row:?}");
    assert_eq!(row.expert_failure, 1.0, "{row:?}");
    assert!(row.samples > 0 && row.samples <= 4 * 15, "{row:?}");
    let bad = ImitationSettings { max_tilt_rad: 0.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("max_tilt_rad"));
}

#[test]
fn the_experts_settings_come_from_the_training_toml() {
    let text = "[imitation]\nrounds = 2\nloss = \"action\"\n[imitation.expert_wbc.drive]\nreference = \"feedback\"\n";
    let s: TrainSettings = toml::from_str(text).unwrap();
    assert_eq!(s.imitation.loss, wqm_train::imitate::ImitationLoss::Action);
    // The action loss weighs every action 1; the torque loss Kp s / tau_max (wheels Kd s).
    let robot = Robot::wqm().unwrap();
    let contract = wqm_train::actor_contract(&robot).unwrap();
    let action = wqm_train::imitate::loss_weights(&contract, wqm_train::imitate::ImitationLoss::Action);
    assert!(action.len() == contract.joint_map.len() && action.iter().all(|w| *w == 1.0));
    let torque = wqm_train::imitate::loss_weights(&contract, wqm_train::imitate::ImitationLoss::Torque);
    let wrist = contract.joint_map.len() - 1;
    let expected = contract.config.kp[wrist] * contract.scale[wrist] / contract.torque_limits[wrist];
    assert!((torque[wrist] as f64 - expected).abs() < 1e-6 * expected, "{} vs {expected}", torque[wrist]);
    assert_eq!(s.imitation.expert_wbc.drive.reference, wqm_wbc::TrunkReference::Feedback);
    assert_eq!(s.imitation.expert_wbc.ee, wqm_wbc::WbcSettings::default().ee, "the rest keeps its defaults");
    // The resolved settings write and read back the same.
    let back: TrainSettings = toml::from_str(&toml::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
    // A misspelled key inside the expert's table is refused by name.
    let e = toml::from_str::<TrainSettings>("[imitation.expert_wbc.drive]\nrefrence = \"feedback\"\n").unwrap_err().to_string();
    assert!(e.contains("refrence"), "{e}");
    let bad = ImitationSettings { expert_wbc: wqm_wbc::WbcSettings { drive: wqm_wbc::DriveSettings { kp_xy: -1.0, ..Default::default() }, ..Default::default() }, ..ImitationSettings::default() };
    let e = bad.validate().unwrap_err();
    assert!(e.contains("imitation.expert_wbc") && e.contains("drive.kp_xy"), "{e}");
}

#[test]
fn ppo_resumed_from_the_end_of_imitation_starts_from_the_new_settings() {
    let robot = Robot::wqm().unwrap();
    let mut settings = small(2);
    settings.imitation.rounds = 1;
    let (mut t, mut im) = start(&robot, &settings);
    im.round(&mut t).unwrap();
    im.finish(&mut t).unwrap();
    let ck = t.checkpoint();
    assert_eq!(ck.iteration, 0);
    // No PPO yet: the resumed run takes its learning rate and std_after from the new settings.
    let mut next = ck.clone();
    next.settings.ppo.learning_rate = 3e-4;
    next.settings.imitation.std_after = 0.05;
    let r = Trainer::resume(&robot, next, None).unwrap();
    assert_eq!(r.learner.lr.lr, 3e-4);
    let std = r.learner.model.log_std.val().exp().into_data().to_vec::<f32>().unwrap();
    assert!(std.iter().all(|s| (s - 0.05).abs() < 1e-6), "{std:?}");
    assert_eq!(r.checkpoint().actor, ck.actor, "the cloned actor itself is kept");
    // After PPO iterations the checkpoint's own (adapted) rate and std are kept.
    let mut t = Trainer::resume(&robot, ck, Some(1)).unwrap();
    t.iterate().unwrap();
    let mut after = t.checkpoint();
    let (lr, std) = (after.learning_rate, after.log_std.clone());
    after.settings.ppo.learning_rate = 3e-4;
    after.settings.imitation.std_after = 0.05;
    let r = Trainer::resume(&robot, after.clone(), None).unwrap();
    assert_eq!(r.learner.lr.lr, lr);
    assert_eq!(r.checkpoint().log_std, std);
    // ... unless resume_std asks for another std, on every action; the rate is still kept.
    assert!(std.iter().all(|s| (s.exp() - 0.07).abs() > 1e-3), "the checkpoint's std is not the one asked for: {std:?}");
    after.settings.resume_std = Some(0.07);
    let r = Trainer::resume(&robot, after.clone(), None).unwrap();
    assert_eq!(r.learner.lr.lr, lr);
    let resumed = r.checkpoint().log_std;
    assert_eq!(resumed.len(), std.len());
    assert!(resumed.iter().all(|s| (s.exp() - 0.07).abs() < 1e-6), "{resumed:?}");
    // A std that is not a positive number is refused by name.
    for bad in [0.0, -0.1, f64::NAN] {
        after.settings.resume_std = Some(bad);
        let Err(e) = Trainer::resume(&robot, after.clone(), None) else { panic!("resume_std = {bad} was accepted") };
        assert!(e.to_string().contains("resume_std"), "{e}");
    }
}

#[test]
fn the_bundled_recipe_parses_and_pins_its_experts_planner() {
    let s: TrainSettings = toml::from_str(include_str!("../../models/policies/rfm/train.toml")).unwrap();
    s.imitation.validate().unwrap();
    let e = &s.imitation.expert_wbc;
    let d = &e.drive;
    assert_eq!(d.reference, wqm_wbc::TrunkReference::Feedback);
    assert_eq!(d.stance_heading, wqm_wbc::StanceHeading::Target);
    assert_eq!(d.reach_yaw_rad, 1.2, "the turning planner");
    assert!(!e.skid.enabled, "the expert trained without skid steering");
    assert_eq!((e.com.weight, e.solver.direct_first, e.wheel_placement.weight), (30.0, true, 5.0));
    assert_eq!((s.imitation.rounds, s.seed, s.envs), (100, 1, 32));
    // The fourth recipe: the arm labelled by differential IK, targets up to the stand EE's height.
    assert_eq!((s.imitation.arm_labels, s.imitation.arm_ik_gain, s.imitation.arm_ik_max_error), (wqm_train::imitate::ArmLabels::Ik, 0.3, None));
    assert_eq!(s.env.target_height_m, [0.2, 1.25]);
    // The fifth recipe: the rotation error labelled at its own gain.
    assert_eq!(s.imitation.arm_ik_gain_rot, Some(0.6));
    // The PPO phases carry the imitation's tables unchanged but for the std after it (a resumed
    // run does not imitate again).
    for ppo in [include_str!("../../models/policies/rfm/ppo.toml"), include_str!("../../models/policies/rfm/ppo_precision.toml")] {
        let ppo: TrainSettings = toml::from_str(ppo).unwrap();
        assert_eq!(ImitationSettings { std_after: s.imitation.std_after, ..ppo.imitation }, s.imitation);
    }
}

#[test]
fn the_bundled_ppo_phases_parse_and_the_precision_phase_changes_only_what_it_names() {
    let ppo: TrainSettings = toml::from_str(include_str!("../../models/policies/rfm/ppo.toml")).unwrap();
    let precision: TrainSettings = toml::from_str(include_str!("../../models/policies/rfm/ppo_precision.toml")).unwrap();
    for s in [&ppo, &precision] {
        s.imitation.validate().unwrap();
        s.env.rfm.validate().unwrap();
        assert!(s.freeze_obs_normalizer && s.env.only_positive_rewards && s.env.termination_penalty == -1.0);
    }
    // The second phase: the seed's clip of the cumulative penalty, 50 critic-only iterations of 150.
    assert_eq!((ppo.env.rfm.cumulative_clip, ppo.critic_warmup, ppo.iterations), (20.0, 50, 150));
    // The third resumes where the second ends: 50 more critic-only iterations on its reward, then
    // 200 PPO iterations.
    assert_eq!(precision.critic_warmup, ppo.iterations + 50);
    assert_eq!(precision.iterations, precision.critic_warmup + 200);
    assert_eq!(precision.env.rfm.cumulative_clip, 3.0);
    assert_eq!((precision.ppo.desired_kl, precision.ppo.min_learning_rate), (0.03, 1e-6));
    // Everything else is the second phase's.
    let mut same = precision.clone();
    same.iterations = ppo.iterations;
    same.critic_warmup = ppo.critic_warmup;
    same.ppo.desired_kl = ppo.ppo.desired_kl;
    same.ppo.min_learning_rate = ppo.ppo.min_learning_rate;
    same.env.rfm.cumulative_clip = ppo.env.rfm.cumulative_clip;
    assert_eq!(same, ppo);
}

#[test]
fn the_bundled_fourth_phase_changes_only_the_legs_damping_the_episodes_and_the_facing_factor() {
    let precision: TrainSettings = toml::from_str(include_str!("../../models/policies/rfm/ppo_precision.toml")).unwrap();
    let damped: TrainSettings = toml::from_str(include_str!("../../models/policies/rfm/ppo_damped.toml")).unwrap();
    damped.imitation.validate().unwrap();
    damped.env.rfm.validate().unwrap();
    // It resumes where the third phase's bundled run ends (350): 30 critic-only iterations on the
    // changed robot and reward, then 120 PPO iterations.
    assert_eq!((damped.critic_warmup, damped.iterations), (380, 500));
    assert_eq!(damped.leg_kd_scale, Some(2.0));
    assert_eq!(damped.env.episode_s, 16.0);
    assert_eq!((damped.env.rfm.face_bearing_sq, damped.env.rfm.face_dead_zone_rad), (Some(1.0), 0.5));
    // Everything else is the third phase's.
    let mut same = damped.clone();
    same.iterations = precision.iterations;
    same.critic_warmup = precision.critic_warmup;
    same.leg_kd_scale = precision.leg_kd_scale;
    same.env.episode_s = precision.env.episode_s;
    same.env.rfm.face_bearing_sq = precision.env.rfm.face_bearing_sq;
    same.env.rfm.face_dead_zone_rad = precision.env.rfm.face_dead_zone_rad;
    assert_eq!(same, precision);
}

#[test]
fn the_learning_rate_falls_geometrically_once_beta_has_settled_and_is_checked() {
    let s = ImitationSettings { rounds: 6, beta_rounds: 2, learning_rate: 1e-3, learning_rate_final: Some(1e-5), ..ImitationSettings::default() };
    let lr: Vec<f64> = (0..6).map(|r| s.learning_rate_at(r)).collect();
    // Rounds 0..=2 at the start rate, then a factor 100^(1/3) per round to 1e-5 at the last (round 5).
    let expected = [1e-3, 1e-3, 1e-3, 1e-3 * 10f64.powf(-2.0 / 3.0), 1e-3 * 10f64.powf(-4.0 / 3.0), 1e-5];
    for (r, (a, b)) in lr.iter().zip(expected).enumerate() {
        assert!((a - b).abs() < 1e-12 * b.max(1e-9) + 1e-15, "round {r}: {a} vs {b}");
    }
    assert!(lr.windows(2).all(|w| w[1] <= w[0]), "{lr:?}");
    // Without a final rate the rate is constant.
    let flat = ImitationSettings { rounds: 6, beta_rounds: 2, ..ImitationSettings::default() };
    assert!((0..6).all(|r| flat.learning_rate_at(r) == flat.learning_rate));
    // A final rate above the start or not positive is refused by name.
    for bad in [2e-3, 0.0, -1e-4] {
        let e = ImitationSettings { learning_rate_final: Some(bad), ..ImitationSettings::default() }.validate().unwrap_err();
        assert!(e.contains("learning_rate_final"), "{e}");
    }
    let parsed: TrainSettings = toml::from_str("[imitation]\nlearning_rate_final = 1e-4\nfinal_updates = 300\n").unwrap();
    assert_eq!(parsed.imitation.learning_rate_final, Some(1e-4));
    assert_eq!(parsed.imitation.final_updates, 300);
}

#[test]
fn the_final_fit_lowers_the_loss_on_the_aggregate() {
    let robot = Robot::wqm().unwrap();
    let mut settings = small(5);
    settings.imitation.rounds = 3;
    settings.imitation.updates_per_round = 10;
    settings.imitation.final_updates = 400;
    let (mut t, mut im) = start(&robot, &settings);
    for _ in 0..3 {
        im.round(&mut t).unwrap();
    }
    let before_actor = t.export().unwrap().actor;
    let (before, after) = im.final_fit(&mut t);
    assert!(before.is_finite() && after.is_finite());
    assert!(after < 0.7 * before, "aggregate loss {before} -> {after}");
    assert_ne!(t.export().unwrap().actor, before_actor, "the fit changed the exported actor");
    assert_eq!(im.samples(), 3 * 4 * 15);
}

#[test]
fn action_noise_moves_the_visited_states_and_repeats_with_the_seed() {
    let robot = Robot::wqm().unwrap();
    let run = |noise: f64| {
        let mut settings = small(4);
        settings.imitation.rounds = 1;
        settings.imitation.action_noise = noise;
        let (mut t, mut im) = start(&robot, &settings);
        // 15 of the episode's 30 steps: the state is mid-episode.
        let rows = im.round(&mut t).unwrap().to_csv(false);
        let obs = t.envs().envs()[0].observation().to_vec();
        (rows, obs)
    };
    let (quiet, quiet_obs) = run(0.0);
    let (noisy, noisy_obs) = run(0.1);
    let (again, again_obs) = run(0.1);
    assert_eq!(noisy, again, "same seed, same noise");
    assert_eq!(noisy_obs, again_obs);
    // Round 1 is acted by the expert alone: with noise its environments reach other states
    // (and so other labels).
    let moved = quiet_obs.iter().zip(&noisy_obs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(moved > 1e-3, "the noise moved the state by {moved}");
    assert_ne!(quiet, noisy);
    let mut bad = small(0);
    bad.imitation.action_noise = -0.1;
    // The trainer checks the imitation settings before it builds anything.
    let e = Trainer::new(&robot, bad).unwrap_err().to_string();
    assert!(e.contains("action_noise"), "{e}");
}

#[test]
fn the_arm_and_wheel_loss_factors_weigh_their_own_actions_only() {
    let robot = Robot::wqm().unwrap();
    let mut settings = small(0);
    settings.imitation.arm_loss_factor = 9.0;
    settings.imitation.wheel_loss_factor = 4.0;
    let (t, im) = start(&robot, &settings);
    let contract = t.contract().clone();
    let plain = wqm_train::imitate::loss_weights(&contract, settings.imitation.loss);
    let (mut arm, mut wheel) = (0, 0);
    for (k, name) in contract.config.joint_names.iter().enumerate() {
        let f = im.weights()[k] / plain[k];
        if name.starts_with("arm_") {
            arm += 1;
            assert!((f - 3.0).abs() < 1e-6, "{name}: factor {f}");
        } else if name.ends_with("_WHL") {
            wheel += 1;
            assert!((f - 2.0).abs() < 1e-6, "{name}: factor {f}");
        } else {
            assert!((f - 1.0).abs() < 1e-6, "{name}: factor {f}");
        }
    }
    assert_eq!((arm, wheel), (6, 4));
    // Round 1 (the expert acts; the same untrained network): the fresh-state loss is logged
    // without the factor, so it is the same as without one, and the loss trained on is not.
    let first_round = |factor: f64| {
        let mut s = small(0);
        s.imitation.arm_loss_factor = factor;
        let (mut t, mut im) = start(&robot, &s);
        im.round(&mut t).unwrap()
    };
    let (one, nine) = (first_round(1.0), first_round(9.0));
    assert_eq!(one.fresh_loss, nine.fresh_loss);
    assert!((one.train_loss - nine.train_loss).abs() > 1e-3 * one.train_loss, "{} vs {}", one.train_loss, nine.train_loss);
    settings.imitation.arm_loss_factor = 0.0;
    let e = Trainer::new(&robot, settings.clone()).unwrap_err().to_string();
    assert!(e.contains("arm_loss_factor"), "{e}");
    settings.imitation.arm_loss_factor = 1.0;
    settings.imitation.wheel_loss_factor = -2.0;
    let e = Trainer::new(&robot, settings).unwrap_err().to_string();
    assert!(e.contains("wheel_loss_factor"), "{e}");
}

/// The EE placement at `q` (forward kinematics into `data`).
fn ee_of(robot: &Robot, data: &mut wqm_models::Data, q: &nalgebra::DVector<f64>) -> wqm_models::SE3 {
    wqm_models::forward_kinematics(&robot.model, data, q).unwrap();
    wqm_models::update_frame_placements(&robot.model, data);
    data.o_m_f[robot.ids.ee_frame]
}

/// The setting of the arm's IK-label tests: the moving environment's contract and
/// configuration, the EE there, the gravity torques and the arm's action indices.
struct ArmIkCase {
    contract: wqm_policy::Contract,
    q: nalgebra::DVector<f64>,
    ee: wqm_models::SE3,
    g: nalgebra::DVector<f64>,
    arm: Vec<usize>,
}

/// A target 2.7 cm and 0.05 rad from `ee`.
fn small_error_target(ee: &wqm_models::SE3) -> wqm_models::SE3 {
    let mut target = *ee;
    target.translation += nalgebra::Vector3::new(0.02, -0.01, 0.015);
    target.rotation = wqm_models::spatial::exp3(&nalgebra::Vector3::new(0.0, 0.03, 0.04)) * ee.rotation;
    target
}

/// The position and rotation errors (m, rad) of `at` from `target`.
fn pose_error(target: &wqm_models::SE3, at: &wqm_models::SE3) -> (f64, f64) {
    let p = (target.translation - at.translation).norm();
    let r = wqm_models::spatial::log3(&(target.rotation * at.rotation.transpose())).norm();
    (p, r)
}

fn arm_ik_case(robot: &Robot) -> ArmIkCase {
    let (contract, env, _) = common::moving_env(robot);
    let q = env.with_measurement(|m, _| m.q.clone());
    let mut data = wqm_models::Data::new(&robot.model);
    let ee = ee_of(robot, &mut data, &q);
    let g = wqm_models::generalized_gravity(&robot.model, &mut data, &q).unwrap().clone();
    let cfg = &contract.config;
    let arm: Vec<usize> = (0..contract.joint_map.len()).filter(|&k| cfg.joint_names[k].starts_with("arm_")).collect();
    assert_eq!(arm.len(), 6);
    ArmIkCase { contract, q, ee, g, arm }
}

#[test]
fn the_ik_arm_labels_step_the_arm_toward_the_target_and_hold_it_against_gravity() {
    use wqm_models::{Data, SE3};
    let robot = Robot::wqm().unwrap();
    let ArmIkCase { contract, q, ee, g, arm } = arm_ik_case(&robot);
    let model = &robot.model;
    let mut data = Data::new(model);
    let ee_at = |data: &mut Data, q: &nalgebra::DVector<f64>| ee_of(&robot, data, q);
    let wbc = wqm_wbc::WbcSettings::default();
    let cfg = &contract.config;
    let n = contract.joint_map.len();
    let torque_labels: Vec<f32> = (0..n).map(|k| 0.1 * k as f32 - 1.0).collect();
    // The arm's joint step the label asks for, gravity's share taken out: q* - q - g / Kp.
    let step_of = |label: &[f32], k: usize| {
        let joint = &model.joints()[contract.joint_map[k]];
        f64::from(label[k]) * contract.scale[k] + cfg.default_joint_pos[k] - q[joint.idx_q] - g[joint.idx_v] / cfg.kp[k]
    };
    let label_clipped = |target: &SE3, gain: f64, d: f64, clip: Option<[f64; 2]>| {
        let mut ik = wqm_train::imitate::ArmIkLabels::new(&robot, &contract, &wbc, gain, clip).unwrap();
        let mut label = torque_labels.clone();
        assert!(ik.blend(&robot, &contract, &q, target, d, &mut label));
        label
    };
    let label_for = |target: &SE3, gain: f64, d: f64| label_clipped(target, gain, d, None);
    // On the target, in manipulation (D = 0): the arm holds where it is, its PD torque at rest
    // is the gravity torque, and no other action is touched.
    let on = label_for(&ee, 1.0, 0.0);
    for k in 0..n {
        if arm.contains(&k) {
            assert!(step_of(&on, k).abs() < 1e-5, "{}: step {}", cfg.joint_names[k], step_of(&on, k));
        } else {
            assert_eq!(on[k], torque_labels[k], "{} left alone", cfg.joint_names[k]);
        }
    }
    assert!(arm.iter().any(|&k| g[model.joints()[contract.joint_map[k]].idx_v].abs() > 0.5), "gravity loads the arm");
    // A small error (2.7 cm, 0.05 rad): the step, applied to the kinematics, removes about the
    // gain's share of it (checked on the forward kinematics, not on the Jacobian it came from).
    let target = small_error_target(&ee);
    let error = |at: &SE3| pose_error(&target, at);
    let (p0, r0) = error(&ee);
    for gain in [1.0, 0.3] {
        let label = label_for(&target, gain, 0.0);
        let mut q1 = q.clone();
        for &k in &arm {
            q1[model.joints()[contract.joint_map[k]].idx_q] += step_of(&label, k);
        }
        let (p1, r1) = error(&ee_at(&mut data, &q1));
        // The damping of the least squares keeps a part of the error (a quarter of the position
        // error at gain 1 here); the step never overshoots the target.
        let within = |ratio: f64| ratio <= 1.0 - 0.7 * gain && ratio >= 1.0 - 1.05 * gain;
        assert!(within(p1 / p0) && within(r1 / r0), "gain {gain}: position {p0:.4} -> {p1:.4}, rotation {r0:.4} -> {r1:.4}");
    }
    // A far target: the step is that of the clipped error (0.15 m), not of the full metre.
    let mut far = ee;
    far.translation += nalgebra::Vector3::new(1.0, 0.0, 0.0);
    let mut moved_by = |clip: Option<[f64; 2]>| {
        let label = label_clipped(&far, 1.0, 0.0, clip);
        let mut q1 = q.clone();
        for &k in &arm {
            q1[model.joints()[contract.joint_map[k]].idx_q] += step_of(&label, k);
        }
        (ee_at(&mut data, &q1).translation - ee.translation).norm()
    };
    let moved = moved_by(None);
    assert!(moved > 0.05 && moved < wbc.ee.max_error_m * 1.2, "moved {moved} m toward a target 1 m away");
    // ... or of the labeller's own clip (arm_ik_max_error).
    let moved = moved_by(Some([0.03, 0.1]));
    assert!(moved > 0.01 && moved < 0.03 * 1.2, "moved {moved} m with a 3 cm clip");
    // Locomotion (D = 1): the torque labels; D = 1/2: halfway between the two.
    assert_eq!(label_for(&target, 1.0, 1.0), torque_labels);
    let half = label_for(&target, 1.0, 0.5);
    let full = label_for(&target, 1.0, 0.0);
    for &k in &arm {
        let mid = 0.5 * (full[k] + torque_labels[k]);
        assert!((half[k] - mid).abs() < 1e-5, "{}: {} vs {}", cfg.joint_names[k], half[k], mid);
    }
    // The gain is checked by name; the setting is read from the training TOML and a round runs.
    let bad = ImitationSettings { arm_ik_gain: 0.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("arm_ik_gain"));
    let bad = ImitationSettings { arm_ik_max_error: Some([0.05, -1.0]), ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("arm_ik_max_error"));
    let parsed: ImitationSettings = toml::from_str("arm_labels = \"ik\"\narm_ik_gain = 0.3").unwrap();
    assert_eq!((parsed.arm_labels, parsed.arm_ik_gain), (wqm_train::imitate::ArmLabels::Ik, 0.3));
    // Round 1 (the expert acts, the same untrained network): the labels trained on are not the
    // torque labels.
    let first_round = |labels: wqm_train::imitate::ArmLabels| {
        let mut s = small(0);
        s.imitation.arm_labels = labels;
        let (mut t, mut im) = start(&robot, &s);
        im.round(&mut t).unwrap()
    };
    let (ik_row, torque_row) = (first_round(parsed.arm_labels), first_round(wqm_train::imitate::ArmLabels::Torque));
    assert!(ik_row.samples > 0 && ik_row.train_loss.is_finite(), "{ik_row:?}");
    assert!((ik_row.train_loss - torque_row.train_loss).abs() > 1e-3 * torque_row.train_loss, "{} vs {}", ik_row.train_loss, torque_row.train_loss);
    let e = toml::from_str::<ImitationSettings>("arm_labels = \"joint\"").unwrap_err().to_string();
    assert!(e.contains("torque") && e.contains("ik"), "{e}");
}

#[test]
fn the_rotation_gain_of_the_ik_arm_labels_removes_its_share_of_the_rotation_error_and_leaves_the_position_gain() {
    use wqm_models::{Data, SE3};
    let robot = Robot::wqm().unwrap();
    let ArmIkCase { contract, q, ee, g, arm } = arm_ik_case(&robot);
    let model = &robot.model;
    let mut data = Data::new(model);
    let wbc = wqm_wbc::WbcSettings::default();
    let cfg = &contract.config;
    let n = contract.joint_map.len();
    let torque_labels = vec![0.0f32; n];
    // The EE after the arm's step that a label asks for (gravity's share taken out).
    let mut ee_after = |label: &[f32]| {
        let mut q1 = q.clone();
        for &k in &arm {
            let joint = &model.joints()[contract.joint_map[k]];
            q1[joint.idx_q] = f64::from(label[k]) * contract.scale[k] + cfg.default_joint_pos[k] - g[joint.idx_v] / cfg.kp[k];
        }
        ee_of(&robot, &mut data, &q1)
    };
    let label = |target: &SE3, gain: f64, gain_rot: Option<f64>| {
        let ik = wqm_train::imitate::ArmIkLabels::new(&robot, &contract, &wbc, gain, None).unwrap();
        let mut ik = match gain_rot {
            Some(k) => ik.with_rotation_gain(k),
            None => ik,
        };
        let mut out = torque_labels.clone();
        assert!(ik.blend(&robot, &contract, &q, target, 0.0, &mut out));
        out
    };
    // A 2.7 cm, 0.05 rad error, as in the test of the one gain.
    let target = small_error_target(&ee);
    let error = |at: &SE3| pose_error(&target, at);
    let (p0, r0) = error(&ee);
    // The rotation gain equal to the position's gives the one-gain label.
    let (one, same) = (label(&target, 0.3, None), label(&target, 0.3, Some(0.3)));
    for k in 0..n {
        assert!((one[k] - same[k]).abs() < 1e-6, "{}: {} vs {}", cfg.joint_names[k], one[k], same[k]);
    }
    // Position gain 0.3, rotation gain 1: the step removes most of the rotation error (here
    // 0.050 -> 0.003 rad) where one gain of 0.3 removes about 30 % of it (-> 0.036 rad). The
    // position's share shrinks a little (here 25 % -> 20 % of the error), as the larger wrist
    // step moves the EE point through the arm's coupling and the damping.
    let (p1, r1) = error(&ee_after(&label(&target, 0.3, Some(1.0))));
    let (_, r3) = error(&ee_after(&one));
    assert!(p1 / p0 <= 1.0 - 0.5 * 0.3 && p1 / p0 >= 1.0 - 1.05 * 0.3, "position {p0:.4} -> {p1:.4}");
    assert!(r1 / r0 <= 1.0 - 0.7 && r1 / r0 >= 0.0, "rotation {r0:.4} -> {r1:.4}");
    assert!(r3 / r0 >= 1.0 - 1.05 * 0.3 && r1 < 0.5 * r3, "one gain: rotation {r0:.4} -> {r3:.4}; two gains: {r1:.4}");
    // The setting is read from the training TOML, checked by name, and reaches the labels: the
    // first round (the expert acts, the same untrained network) trains on other labels.
    let parsed: ImitationSettings = toml::from_str("arm_labels = \"ik\"\narm_ik_gain = 0.3\narm_ik_gain_rot = 1.0").unwrap();
    assert_eq!((parsed.arm_ik_gain, parsed.arm_ik_gain_rot), (0.3, Some(1.0)));
    assert_eq!(ImitationSettings::default().arm_ik_gain_rot, None);
    let bad = ImitationSettings { arm_ik_gain_rot: Some(2.5), ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("arm_ik_gain_rot"));
    let bad = ImitationSettings { arm_ik_gain_rot: Some(-1.0), ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("arm_ik_gain_rot"));
    let first_round = |gain_rot: Option<f64>| {
        let mut s = small(0);
        s.imitation.arm_labels = wqm_train::imitate::ArmLabels::Ik;
        s.imitation.arm_ik_gain = 0.3;
        s.imitation.arm_ik_gain_rot = gain_rot;
        let (mut t, mut im) = start(&robot, &s);
        im.round(&mut t).unwrap()
    };
    let (two, one_gain) = (first_round(Some(1.0)), first_round(None));
    assert!(two.samples > 0 && two.train_loss.is_finite(), "{two:?}");
    assert!((two.train_loss - one_gain.train_loss).abs() > 1e-3 * one_gain.train_loss, "{} vs {}", two.train_loss, one_gain.train_loss);
}

#[test]
fn the_kinematic_wheel_labels_roll_the_trunk_toward_the_stance_or_along_the_experts_reference() {
    use wqm_models::{compute_joint_jacobians, forward_kinematics, frame_jacobian, update_frame_placements, Data, ReferenceFrame, SE3};
    use wqm_train::imitate::{WheelLabels, WheelStanceLabels};
    let robot = Robot::wqm().unwrap();
    let (contract, env, _) = common::moving_env(&robot);
    let model = &robot.model;
    let (q, qdot) = env.with_measurement(|m, _| (m.q.clone(), m.v.clone()));
    let contact = vec![true; 4];
    let meas = Measurement { t_s: 0.0, q: &q, v: &qdot, wheel_contact: &contact };
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &q).unwrap();
    update_frame_placements(model, &mut data);
    compute_joint_jacobians(model, &mut data);
    let base = data.o_m_f[robot.ids.base_frame];
    let x = base.rotation.column(0);
    let h = nalgebra::Vector3::new(x[0], x[1], 0.0).normalize();
    let n = contract.joint_map.len();
    let wheels: Vec<usize> = (0..n).filter(|&k| contract.is_wheel[k]).collect();
    assert_eq!(wheels.len(), 4);
    // Torque labels, the wheels' at zero torque: the measured speed over the action scale (a
    // torque label is `(qdot + tau/Kd)/s`), so that a kinematic label is the kinematic speed.
    let wheel_speed = |k: usize| qdot[model.joints()[contract.joint_map[k]].idx_v];
    let torque_labels: Vec<f32> = (0..n).map(|k| if contract.is_wheel[k] { (wheel_speed(k) / contract.scale[k]) as f32 } else { 0.1 * k as f32 - 1.0 }).collect();
    assert!(wheels.iter().any(|&k| wheel_speed(k).abs() > 1e-3), "the wheels turn in the moving state");
    let (gain, v_max) = (1.5, 0.4);
    let mut ws = WheelStanceLabels::new(&robot, &contract, gain, v_max).unwrap();
    // The standoff is the stand pose's EE distance ahead of the base origin (about half a metre).
    let standoff = ws.standoff_m();
    assert!(standoff > 0.3 && standoff < 0.8, "standoff {standoff} m");
    let target_at = |along: f64| SE3::new(base.rotation, base.translation + h * along + nalgebra::Vector3::new(-h.y, h.x, 0.0) * 0.2);
    let mut label_for = |along: f64, d: f64| {
        let mut label = torque_labels.clone();
        assert!(ws.blend(&robot, &contract, &meas, &target_at(along), d, &mut label));
        label
    };
    // The trunk motion a label's wheel speeds roll it at, checked on the model's own wheel
    // Jacobians (not on the labeller's axle geometry): with the trunk translating at `u` along
    // the heading and turning at `yaw_rate` about the base origin, and each wheel spinning at its
    // label, the rim point under the axle must not slip along the wheel's rolling direction.
    // Returns the largest slip over the wheels, m/s.
    let r = robot.spec.wheel_radius_m;
    let slip = |label: &[f32], u: f64, yaw_rate: f64| {
        let mut worst: f64 = 0.0;
        for &k in &wheels {
            let joint = &model.joints()[contract.joint_map[k]];
            let mut v = nalgebra::DVector::zeros(model.nv());
            // The free flyer's rates are in the base frame.
            v.fixed_rows_mut::<3>(0).copy_from(&(base.rotation.transpose() * (h * u)));
            v.fixed_rows_mut::<3>(3).copy_from(&(base.rotation.transpose() * (nalgebra::Vector3::z() * yaw_rate)));
            v[joint.idx_v] = f64::from(label[k]) * contract.scale[k];
            // The wheel body's frame (the spin is in its Jacobian) and the rim point under it.
            let frame = model.frames().iter().position(|f| f.body == joint.body && f.kind == wqm_models::FrameKind::Body).unwrap();
            let mut jac = nalgebra::Matrix6xX::zeros(model.nv());
            frame_jacobian(model, &data, frame, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
            let twist = &jac * &v;
            let lin = twist.fixed_rows::<3>(0).into_owned();
            let ang = twist.fixed_rows::<3>(3).into_owned();
            let axle = data.o_m_f[frame].rotation * joint.axis;
            let r_c = wqm_wbc::kinematics::rim_offset(&axle, r);
            let rolling = axle.cross(&r_c).normalize();
            let contact = lin + ang.cross(&r_c);
            worst = worst.max(contact.dot(&rolling).abs());
        }
        worst
    };
    // Manipulation (D = 0), the target 0.1 m beyond the stance: the wheels roll the trunk forward
    // at gain x 0.1 m; every other action is left alone.
    let ahead = label_for(standoff + 0.1, 0.0);
    let u = gain * 0.1;
    assert!(slip(&ahead, u, 0.0) < 0.02 * u, "slip {} m/s at {u} m/s", slip(&ahead, u, 0.0));
    assert!(slip(&ahead, 2.0 * u, 0.0) > 0.5 * u, "the check sees a wrong speed");
    for k in (0..n).filter(|k| !wheels.contains(k)) {
        assert_eq!(ahead[k], torque_labels[k], "{} left alone", contract.config.joint_names[k]);
    }
    // At the stance the wheels stop (an absolute zero speed, whatever the torque labels said);
    // behind it they back up; far away the speed is clipped.
    let at = label_for(standoff, 0.0);
    assert!(wheels.iter().all(|&k| at[k].abs() < 1e-5), "{:?}", wheels.iter().map(|&k| at[k]).collect::<Vec<_>>());
    // The expert's torque is kept on top: a torque label tau/Kd above the measured speed gives a
    // kinematic label tau/Kd above the kinematic speed.
    let mut with_torque: Vec<f32> = torque_labels.iter().enumerate().map(|(k, &l)| if contract.is_wheel[k] { l + 0.3 } else { l }).collect();
    let mut fresh = WheelStanceLabels::new(&robot, &contract, gain, v_max).unwrap();
    assert!(fresh.blend(&robot, &contract, &meas, &target_at(standoff), 0.0, &mut with_torque));
    assert!(wheels.iter().all(|&k| (with_torque[k] - 0.3).abs() < 1e-5), "{:?}", wheels.iter().map(|&k| with_torque[k]).collect::<Vec<_>>());
    let back = label_for(standoff - 0.1, 0.0);
    assert!(slip(&back, -u, 0.0) < 0.02 * u, "backing up: slip {}", slip(&back, -u, 0.0));
    let far = label_for(standoff + 3.0, 0.0);
    assert!(slip(&far, v_max, 0.0) < 0.02 * v_max, "clipped at {v_max} m/s: slip {}", slip(&far, v_max, 0.0));
    // Turning (a positive yaw gain): a target 0.1 m beyond the stance whose orientation asks for
    // a heading 0.25 rad to the left turns the trunk at k_psi x 0.25 and drives it at half the
    // speed (the drive fades out toward turn_first = 0.5 rad); far off the heading, it only
    // turns, at the clipped rate. Without the gain (above) the same labels do not turn.
    let (yaw_gain, max_yaw_rate) = (0.8, 0.3);
    let mut turning = WheelStanceLabels::new(&robot, &contract, gain, v_max).unwrap().with_turn(yaw_gain, max_yaw_rate, 0.5);
    let yaw = h.y.atan2(h.x);
    let nominal = {
        let stand = robot.pose_q("stand").unwrap();
        let mut d = Data::new(model);
        forward_kinematics(model, &mut d, &stand).unwrap();
        update_frame_placements(model, &mut d);
        d.o_m_f[robot.ids.base_frame].rotation.transpose() * d.o_m_f[robot.ids.ee_frame].rotation
    };
    let turned_target = |error: f64| {
        let mut t = target_at(standoff + 0.1);
        t.rotation = *nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw + error).matrix() * nominal;
        t
    };
    let mut turn_label = |error: f64| {
        let mut label = torque_labels.clone();
        assert!(turning.blend(&robot, &contract, &meas, &turned_target(error), 0.0, &mut label));
        label
    };
    let left = turn_label(0.25);
    assert!(slip(&left, 0.5 * u, yaw_gain * 0.25) < 0.02 * u, "turning: slip {}", slip(&left, 0.5 * u, yaw_gain * 0.25));
    assert!(slip(&left, 0.5 * u, 0.0) > 0.05 * u, "the check sees the turn");
    let only_turn = turn_label(-2.0);
    assert!(slip(&only_turn, 0.0, -max_yaw_rate) < 0.01, "turning in place: slip {}", slip(&only_turn, 0.0, -max_yaw_rate));
    assert!(slip(&ahead, 0.0, 0.0) > 0.5 * u && slip(&ahead, u, 0.0) < 0.02 * u, "without the gain the labels drive straight");
    // The expert's trunk reference (`wheel_labels = "reference"`): the steady rates of its PD,
    // kp/kd times the errors, plus the reference's own rates, whatever the phase.
    let drive = wqm_wbc::DriveSettings::default();
    let (ratio_xy, ratio_yaw) = (drive.kp_xy / drive.kd_xy, drive.kp_yaw / drive.kd_yaw);
    let mut by_ref = WheelStanceLabels::new(&robot, &contract, 1.0, 0.5).unwrap().with_turn(0.0, 0.5, 1.0);
    let mut ref_label = |dx: f64, dyaw: f64, rate_along: f64| {
        let p = base.translation + h * dx;
        let reference = [p.x, p.y, yaw + dyaw, h.x * rate_along, h.y * rate_along, 0.0];
        let mut label = torque_labels.clone();
        assert!(by_ref.blend_reference(&robot, &contract, &meas, &reference, &drive, &mut label));
        label
    };
    let still = ref_label(0.0, 0.0, 0.0);
    assert!(wheels.iter().all(|&k| still[k].abs() < 1e-5), "on the reference the wheels stop");
    let forward = ref_label(0.1, 0.0, 0.05);
    let u_ref = ratio_xy * 0.1 + 0.05;
    assert!(slip(&forward, u_ref, 0.0) < 0.02 * u_ref, "reference ahead: slip {}", slip(&forward, u_ref, 0.0));
    let turn_ref = ref_label(0.0, 0.1, 0.0);
    assert!(slip(&turn_ref, 0.0, ratio_yaw * 0.1) < 0.005, "reference turned: slip {}", slip(&turn_ref, 0.0, ratio_yaw * 0.1));
    assert!(slip(&turn_ref, 0.0, 0.0) > 0.02, "the check sees the reference's turn");
    // The expert labels with its own reference of the tick: a label's wheels are the labeller's
    // on the expert's status, the legs and arm the torque labels; while the expert skid-steers
    // (the WBC's defaults, on this state's target) the wheels slide and the torque labels stay.
    let label_pair = |wbc: wqm_wbc::WbcSettings| {
        let s = ImitationSettings { wheel_labels: WheelLabels::Reference, ..ImitationSettings::default() };
        let mut expert = Expert::new(&robot, wqm_train::imitate::ExpertKind::Wqp, wbc.clone(), false).unwrap().with_labels(&robot, &contract, &s).unwrap();
        let mut plain = Expert::new(&robot, wqm_train::imitate::ExpertKind::Wqp, wbc, false).unwrap();
        expert.reset(&env);
        plain.reset(&env);
        let (mut with_ref, mut torque) = (vec![0.0f32; n], vec![0.0f32; n]);
        assert!(expert.label(&env, &contract, 0.02, &mut with_ref));
        assert!(plain.label(&env, &contract, 0.02, &mut torque));
        (with_ref, torque, expert.status().clone())
    };
    let (skid_ref, skid_torque, skid_status) = label_pair(wqm_wbc::WbcSettings::default());
    assert!(skid_status.skidding, "the default expert skid-steers toward this target");
    assert_eq!(skid_ref, skid_torque);
    let mut rolling = wqm_wbc::WbcSettings::default();
    rolling.skid.enabled = false;
    let (with_ref, torque, status) = label_pair(rolling.clone());
    assert!(!status.skidding);
    let mut expected = torque.clone();
    assert!(by_ref.blend_reference(&robot, &contract, &meas, &status.trunk_reference, &drive, &mut expected));
    assert_eq!(with_ref, expected);
    assert!(wheels.iter().any(|&k| (with_ref[k] - torque[k]).abs() > 1e-3), "the reference labels differ from the torque labels");
    // Above `wheel_torque_above_d` the wheels keep the torque labels: at 0 (every D) the whole
    // label is the torque label, at 1 (no D) the reference label.
    let switched_by = |above: Option<f64>, beyond: Option<f64>| {
        let s = ImitationSettings { wheel_labels: WheelLabels::Reference, wheel_torque_above_d: above, wheel_torque_beyond_m: beyond, ..ImitationSettings::default() };
        let mut expert = Expert::new(&robot, wqm_train::imitate::ExpertKind::Wqp, rolling.clone(), false).unwrap().with_labels(&robot, &contract, &s).unwrap();
        expert.reset(&env);
        let mut label = vec![0.0f32; n];
        assert!(expert.label(&env, &contract, 0.02, &mut label));
        label
    };
    assert_eq!(switched_by(Some(0.0), None), torque, "above D = 0 the torque labels");
    assert_eq!(switched_by(Some(1.0), None), with_ref, "no D is above 1: the reference labels");
    let reference = ImitationSettings { wheel_labels: WheelLabels::Reference, ..ImitationSettings::default() };
    for bad in [-0.1, 1.5, f64::NAN] {
        let e = ImitationSettings { wheel_torque_above_d: Some(bad), ..reference.clone() }.validate().unwrap_err();
        assert!(e.contains("wheel_torque_above_d"), "{e}");
    }
    // A switch without the reference labels would do nothing: refused, naming what it needs.
    let e = ImitationSettings { wheel_torque_above_d: Some(0.5), ..ImitationSettings::default() }.validate().unwrap_err();
    assert!(e.contains("wheel_torque_above_d") && e.contains("reference"), "{e}");
    let e = ImitationSettings { wheel_torque_beyond_m: Some(1.0), wheel_labels: WheelLabels::Stance, ..ImitationSettings::default() }.validate().unwrap_err();
    assert!(e.contains("wheel_torque_beyond_m") && e.contains("reference"), "{e}");
    assert!(ImitationSettings { wheel_torque_above_d: Some(0.5), wheel_torque_beyond_m: Some(1.0), ..reference.clone() }.validate().is_ok());
    // The same on the target's horizontal distance (`wheel_torque_beyond_m`): every target is
    // beyond 0 m, none beyond 100 m.
    assert_eq!(switched_by(None, Some(0.0)), torque, "beyond 0 m the torque labels");
    assert_eq!(switched_by(None, Some(100.0)), with_ref, "within 100 m the reference labels");
    for bad in [-0.1, f64::INFINITY, f64::NAN] {
        let e = ImitationSettings { wheel_torque_beyond_m: Some(bad), ..reference.clone() }.validate().unwrap_err();
        assert!(e.contains("wheel_torque_beyond_m"), "{e}");
    }
    // Locomotion (D = 1): the torque labels; D = 1/2: halfway between the two.
    assert_eq!(label_for(standoff + 0.1, 1.0), torque_labels);
    let half = label_for(standoff + 0.1, 0.5);
    for &k in &wheels {
        let mid = 0.5 * (ahead[k] + torque_labels[k]);
        assert!((half[k] - mid).abs() < 1e-5, "{}: {} vs {}", contract.config.joint_names[k], half[k], mid);
    }
    // The settings are checked by name and read from the training TOML; a round trains on them.
    let bad = ImitationSettings { wheel_stance_gain: -1.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("wheel_stance_gain"));
    let bad = ImitationSettings { wheel_stance_max_speed_mps: f64::NAN, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("wheel_stance_max_speed_mps"));
    let bad = ImitationSettings { wheel_stance_yaw_gain: -0.5, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("wheel_stance_yaw_gain"));
    let bad = ImitationSettings { wheel_stance_max_yaw_rate_rad_s: 0.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("wheel_stance_max_yaw_rate_rad_s"));
    let bad = ImitationSettings { wheel_stance_turn_first_rad: -1.0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("wheel_stance_turn_first_rad"));
    let parsed: ImitationSettings = toml::from_str("wheel_labels = \"stance\"\nwheel_stance_gain = 2.0\nwheel_stance_max_speed_mps = 0.3\nwheel_stance_yaw_gain = 1.5").unwrap();
    assert_eq!((parsed.wheel_labels, parsed.wheel_stance_gain, parsed.wheel_stance_max_speed_mps), (WheelLabels::Stance, 2.0, 0.3));
    assert_eq!((parsed.wheel_stance_yaw_gain, parsed.wheel_stance_max_yaw_rate_rad_s), (1.5, 0.5));
    let e = toml::from_str::<ImitationSettings>("wheel_labels = \"ik\"").unwrap_err().to_string();
    assert!(e.contains("torque") && e.contains("stance"), "{e}");
    let first_round = |labels: WheelLabels| {
        let mut s = small(0);
        s.imitation.wheel_labels = labels;
        // Rolling throughout: a skid-steering expert keeps the torque labels while it slides.
        s.imitation.expert_wbc.skid.enabled = false;
        let (mut t, mut im) = start(&robot, &s);
        im.round(&mut t).unwrap()
    };
    let (stance_row, torque_row) = (first_round(WheelLabels::Stance), first_round(WheelLabels::Torque));
    assert!(stance_row.samples > 0 && stance_row.train_loss.is_finite(), "{stance_row:?}");
    assert!((stance_row.train_loss - torque_row.train_loss).abs() > 1e-3 * torque_row.train_loss, "{} vs {}", stance_row.train_loss, torque_row.train_loss);
}

#[test]
fn the_skid_wheel_labels_take_the_experts_wheel_speed_references_while_it_slides() {
    let robot = Robot::wqm().unwrap();
    let (contract, env, _) = common::moving_env(&robot);
    let model = &robot.model;
    let n = contract.joint_map.len();
    let label_with = |skid_labels: bool, wbc: wqm_wbc::WbcSettings| {
        let s = ImitationSettings { wheel_skid_labels: skid_labels, ..ImitationSettings::default() };
        let mut expert = Expert::new(&robot, wqm_train::imitate::ExpertKind::Wqp, wbc, false).unwrap().with_labels(&robot, &contract, &s).unwrap();
        expert.reset(&env);
        let mut label = vec![0.0f32; n];
        assert!(expert.label(&env, &contract, 0.02, &mut label));
        (label, expert.skid().clone(), expert.torques().to_vec())
    };
    // The WBC's defaults skid-steer toward this state's target: every wheel in contact slides.
    let (with, skid, tau) = label_with(true, wqm_wbc::WbcSettings::default());
    let (plain, plain_skid, plain_tau) = label_with(false, wqm_wbc::WbcSettings::default());
    assert!(skid.sliding && skid.slides.iter().all(|&s| s), "{skid:?}");
    assert_eq!((&plain_skid, &plain_tau), (&skid, &tau), "the flag changes the labels, not the expert");
    // The runner's own PD on each label, at the measured state: the torque labels give the
    // expert's torques; the skid labels add the wheel PD's pull from the measured speed to the
    // expert's speed reference, `tau + Kd (w_ref - qdot)` (within the torque limit), and leave
    // the legs and the arm alone.
    let pd = |label: &[f32]| {
        let mut io = wqm_policy::PolicyIo::new(&robot, contract.clone());
        io.apply_action(label).unwrap();
        let mut out = vec![0.0; n];
        env.with_measurement(|m: &Measurement<'_>, _| io.torques(m, false, None, &mut out));
        out
    };
    let (tau_with, tau_plain) = (pd(&with), pd(&plain));
    let qdot = env.with_measurement(|m, _| m.v.clone());
    let mut pulled = 0;
    for (k, &j) in contract.joint_map.iter().enumerate() {
        let tol = 1e-3 * (1.0 + tau[j].abs());
        assert!((tau_plain[j] - tau[j]).abs() < tol, "{}: torque label {} vs expert {}", model.joints()[j].name, tau_plain[j], tau[j]);
        let Some(i) = robot.ids.wheel.iter().position(|&w| w == j) else {
            assert_eq!(with[k], plain[k], "{}: not a wheel", model.joints()[j].name);
            continue;
        };
        let pull = contract.config.kd[k] * (skid.wheel_speed_ref[i] - qdot[model.joints()[j].idx_v]);
        let limit = contract.torque_limits[k];
        let expected = (tau[j] + pull).clamp(-limit, limit);
        assert!((tau_with[j] - expected).abs() < 1e-3 * (1.0 + expected.abs()), "wheel {i}: PD {} vs expected {expected} (ref {} rad/s)", tau_with[j], skid.wheel_speed_ref[i]);
        pulled += usize::from(pull.abs() > 0.1);
    }
    assert!(pulled > 0, "a wheel's speed is off its reference in this state: {:?}", skid.wheel_speed_ref);
    // A rolling expert (skid steering off) never slides: the flag leaves its labels alone.
    let mut rolling = wqm_wbc::WbcSettings::default();
    rolling.skid.enabled = false;
    let (with, skid, _) = label_with(true, rolling.clone());
    assert!(!skid.sliding);
    assert_eq!(with, label_with(false, rolling).0);
    // Read from the training TOML by name; off by default.
    let parsed: ImitationSettings = toml::from_str("wheel_skid_labels = true").unwrap();
    assert!(parsed.wheel_skid_labels && !ImitationSettings::default().wheel_skid_labels);
}

#[test]
fn the_sliding_states_enter_the_data_set_as_many_times_as_asked() {
    let robot = Robot::wqm().unwrap();
    // One round of 4 environments x 15 steps; the expert (the WBC's defaults) skid-steers toward
    // some of the targets.
    let samples = |copies: usize, skid: bool| {
        let mut s = small(0);
        s.imitation.skid_sample_copies = copies;
        s.imitation.expert_wbc.skid.enabled = skid;
        let (mut t, mut im) = start(&robot, &s);
        let row = im.round(&mut t).unwrap();
        assert_eq!(row.samples, im.samples());
        row.samples
    };
    let (once, thrice) = (samples(1, true), samples(3, true));
    assert!(once <= 60, "{once}");
    let sliding = (thrice - once) / 2;
    assert!(sliding > 0 && thrice == once + 2 * sliding, "once {once}, three copies {thrice}");
    assert!(sliding < once, "only the sliding states are copied: {sliding} of {once}");
    // A rolling expert never slides: the setting adds nothing.
    assert_eq!(samples(3, false), samples(1, false));
    let bad = ImitationSettings { skid_sample_copies: 0, ..ImitationSettings::default() };
    assert!(bad.validate().unwrap_err().contains("skid_sample_copies"));
    let parsed: ImitationSettings = toml::from_str("skid_sample_copies = 4").unwrap();
    assert_eq!((parsed.skid_sample_copies, ImitationSettings::default().skid_sample_copies), (4, 1));
}
