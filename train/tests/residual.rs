//! The residual action head: the hold action holds every joint and wheel through the runner's
//! own PD, and the exported graph (network plus hold) gives the trainer's actions in tract.

mod common;

use wqm_models::{Measurement, Robot};
use wqm_policy::{Contract, Network, ObsKind};
use wqm_train::imitate::{Imitation, ImitationSettings};
use wqm_train::learner::NetworkSettings;
use wqm_train::residual::HoldMap;
use wqm_train::{TrainSettings, Trainer};

#[test]
fn the_hold_action_through_the_policys_pd_is_pure_damping() {
    let robot = Robot::wqm().unwrap();
    let (contract, env, _expert) = common::moving_env(&robot);
    let n = contract.joint_map.len();
    let hold = HoldMap::new(&contract).unwrap();
    assert_eq!(hold.obs_dim, contract.obs_dim);
    let a = hold.apply(env.observation(), 1);
    let mut io = wqm_policy::PolicyIo::new(&robot, contract.clone());
    io.apply_action(&a).unwrap();
    let mut tau = vec![0.0; n];
    env.with_measurement(|m: &Measurement<'_>, _| io.torques(m, false, None, &mut tau));
    let (mut moving, mut off_default) = (0.0f64, 0.0f64);
    env.with_measurement(|m, _| {
        for (k, &j) in contract.joint_map.iter().enumerate() {
            let joint = &robot.model.joints()[j];
            let (q, qd) = (m.q[joint.idx_q], m.v[joint.idx_v]);
            moving = moving.max(qd.abs());
            // Wheels: the velocity servo at the wheel's own speed gives no torque; legs and arm:
            // the PD at the joint's own position is its damper alone (within the torque limit).
            let expected = if contract.is_wheel[k] {
                0.0
            } else {
                off_default = off_default.max((q - contract.config.default_joint_pos[k]).abs());
                (-contract.config.kd[k] * qd).clamp(-contract.torque_limits[k], contract.torque_limits[k])
            };
            // f32 observations: ~1e-7 relative in q, times Kp.
            assert!((tau[j] - expected).abs() < 1e-3 * (1.0 + expected.abs()), "joint {k}: {} vs {expected}", tau[j]);
        }
    });
    assert!(moving > 1e-2 && off_default > 1e-2, "a state off the defaults and moving ({off_default}, {moving})");
}

#[test]
fn a_hold_map_needs_unclipped_joint_terms_and_says_which() {
    let robot = Robot::wqm().unwrap();
    let contract = wqm_train::actor_contract(&robot).unwrap();
    let mut c = contract.config.clone();
    c.observation.iter_mut().filter(|t| t.name == ObsKind::JointVel).for_each(|t| t.clip = 50.0);
    let e = HoldMap::new(&Contract::resolve(c, &robot).unwrap()).unwrap_err();
    assert!(e.contains("joint_vel") && e.contains("no clip"), "{e}");
    let mut c = contract.config.clone();
    c.observation.retain(|t| t.name != ObsKind::NonWheelJointPos);
    let e = HoldMap::new(&Contract::resolve(c, &robot).unwrap()).unwrap_err();
    assert!(e.contains("non_wheel_joint_pos"), "{e}");
    // The observation's scale is undone: joint_vel at scale 0.05 makes the wheels' coefficients
    // 20 times larger and leaves the legs' and the arm's alone.
    let mut c = contract.config.clone();
    c.observation.iter_mut().filter(|t| t.name == ObsKind::JointVel).for_each(|t| t.scale = 0.05);
    let scaled = HoldMap::new(&Contract::resolve(c, &robot).unwrap()).unwrap();
    let plain = HoldMap::new(&contract).unwrap();
    for (p, s) in plain.entries.iter().zip(&scaled.entries) {
        let factor = if contract.is_wheel[p.1] { 20.0 } else { 1.0 };
        assert_eq!((p.0, p.1), (s.0, s.1));
        assert!((s.2 - factor * p.2).abs() < 1e-4 * s.2.abs(), "{p:?} {s:?}");
    }
    // Wheels: 1 / s_w (10 rad/s per unit action); legs: 1 / 0.25.
    let wheel = contract.is_wheel.iter().position(|&w| w).unwrap();
    assert!((plain.entries[wheel].2 - 0.1).abs() < 1e-7 && (plain.entries[0].2 - 4.0).abs() < 1e-6, "{:?}", plain.entries);
}

/// The small imitation run with a residual head, 6 rounds, then 2 PPO iterations of 8 steps.
fn small(seed: u64) -> TrainSettings {
    let base = common::small_imitation(seed);
    TrainSettings {
        iterations: 2,
        steps_per_env: 8,
        observation_extra: vec![ObsKind::BaseLinVel],
        network: NetworkSettings { residual: true, ..base.network.clone() },
        imitation: ImitationSettings { rounds: 6, beta_rounds: 3, ..base.imitation.clone() },
        ..base
    }
}

#[test]
fn a_residual_actor_imitates_then_trains_and_its_export_adds_the_hold_in_the_graph() {
    let robot = Robot::wqm().unwrap();
    let settings = small(4);
    let mut t = Trainer::new(&robot, settings.clone()).unwrap();
    let mut im = Imitation::new(&robot, &mut t, settings.imitation.clone()).unwrap();
    let rows: Vec<_> = (0..settings.imitation.rounds).map(|_| im.round(&mut t).unwrap()).collect();
    im.finish(&mut t).unwrap();
    assert!(rows.iter().all(|r| r.fresh_loss.is_finite() && r.train_loss.is_finite()), "{rows:?}");
    // The network learns the correction: after its steps it fits the first round's data far
    // better than it predicted it.
    assert!(rows[0].train_loss < 0.5 * rows[0].fresh_loss, "{rows:?}");
    // PPO on the residual head (the hold enters the rollout's means and the update's).
    for _ in 0..settings.iterations {
        let row = t.iterate().unwrap();
        assert!(row.kl.is_finite() && row.surrogate_loss.is_finite(), "{row:?}");
    }
    let e = t.export().unwrap();
    let mut net = Network::from_bytes(&e.actor).unwrap();
    assert!(net.operators.iter().any(|o| o == "MatMul"), "{:?}", net.operators);
    let (mut worst, mut hold_size) = (0.0f32, 0.0f32);
    for i in 0..t.envs().len() {
        let obs = t.envs().envs()[i].observation().to_vec();
        let expected = t.act_mean(i);
        let hold = t.hold_actions(&obs, 1);
        hold_size = hold_size.max(hold.iter().fold(0.0, |m, h| m.max(h.abs())));
        let got = net.run(&[&obs]).unwrap().swap_remove(0);
        for (a, b) in got.iter().zip(&expected) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
    }
    assert!(hold_size > 0.1, "the hold is not trivial on these states ({hold_size})");
    assert!(worst < 1e-5, "tract and the trainer differ by {worst:e}");
    // A checkpoint carries the setting: the resumed trainer exports the same graph.
    let resumed = Trainer::resume(&robot, t.checkpoint(), None).unwrap();
    assert_eq!(resumed.export().unwrap().actor, e.actor);
}
