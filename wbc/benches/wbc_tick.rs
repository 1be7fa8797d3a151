//! One control tick of the whole-body controllers (model update, references, formulation,
//! solve(s), torque extraction) on the wqm with four wheel contacts, for the weighted and the
//! hierarchical QP: by default each QP solved directly (no inequality binds on this tick, see
//! `solver.direct_first`); `_clarabel`: every QP solved by Clarabel, updating the
//! fixed-pattern problems in place; `_rebuild`: Clarabel rebuilding them every tick; a
//! hierarchy that solves its first level's QP every tick (`hqp.speculative_first_level` off),
//! and a weighted tick whose wheels slide (skid steering), where a torque limit binds on part
//! of the sway: there the direct solve is tried and declined, then Clarabel solves (the bench
//! prints how many QPs were solved directly), against Clarabel alone (`wqp_sliding_clarabel`);
//! the hierarchy on that tick (`hqp_sliding`: the weighted QP it solves while the wheels slide;
//! `hqp_sliding_levels`: its levels).
//! Run:
//! `cargo bench -p wqm-wbc --bench wbc_tick`.
//!
//! The state moves a little every call (a standing robot swaying, the EE target 5 cm away) so
//! that every tick solves a fresh problem.

mod common;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::hint::black_box;
use wqm_models::{Controller, EeCommand, Measurement, Robot, SE3};
use wqm_wbc::{Mode, WbcSettings};

fn benches(c: &mut Criterion) {
    let robot = Robot::wqm().expect("embedded robot");
    let common::Standing { q0, ee, reach: command } = common::standing(&robot);
    // 3 m behind with the gripper pointing backward: the plan turns, the wheels slide.
    let back = wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, std::f64::consts::PI)) * ee.rotation;
    let behind = EeCommand { world_from_target: SE3::new(back, ee.translation + Vector3::new(-3.0, 0.0, 0.0)), eps_ref: 6.5 };
    let contact = [true; 4];
    let mut group = c.benchmark_group("wbc_tick");
    for (name, mode, rebuild, levels, command) in [
        ("wqp", Mode::Weighted, false, None, command),
        ("hqp", Mode::Hierarchical, false, None, command),
        ("wqp_clarabel", Mode::Weighted, false, None, command),
        ("hqp_clarabel", Mode::Hierarchical, false, None, command),
        ("hqp_full_first_level", Mode::Hierarchical, false, None, command),
        ("wqp_rebuild", Mode::Weighted, true, None, command),
        ("hqp_rebuild", Mode::Hierarchical, true, None, command),
        // Skid steering: every wheel slides (Coulomb friction rows, wheel speed task).
        ("wqp_sliding", Mode::Weighted, false, None, behind),
        ("wqp_sliding_clarabel", Mode::Weighted, false, None, behind),
        // The same tick with the centre-of-mass weight raised for the far target
        // (`com.weight_beyond`).
        ("wqp_sliding_com_beyond", Mode::Weighted, false, None, behind),
        // The hierarchy on the same tick: one weighted QP (`skid.hierarchy_turns`, default),
        // or its levels with sliding contacts.
        ("hqp_sliding", Mode::Hierarchical, false, None, behind),
        ("hqp_sliding_levels", Mode::Hierarchical, false, None, behind),
        // Regularisation weighted inside the task level instead of a level of its own: one QP
        // fewer, at a cost in tracking (see the default levels' doc in `HqpSettings`).
        (
            "hqp_two_task_levels",
            Mode::Hierarchical,
            false,
            Some(vec![
                vec!["trunk_posture"],
                vec!["ee_pose", "drive", "wheel_placement", "wheel_spin", "posture", "contact_force", "torque"],
                vec!["arm_stow"],
            ]),
            command,
        ),
    ] {
        let mut s = WbcSettings::default();
        if let Some(levels) = levels {
            s.hqp.levels = levels.iter().map(|l: &Vec<&str>| l.iter().map(|n| n.to_string()).collect()).collect();
        }
        s.solver.rebuild_each_tick = rebuild;
        let clarabel = rebuild || name.ends_with("_clarabel");
        s.solver.direct_first = !clarabel;
        s.hqp.speculative_first_level = name != "hqp_full_first_level";
        if name == "wqp_sliding_com_beyond" {
            s.com.weight_beyond = Some(300.0);
        }
        if name == "hqp_sliding_levels" {
            s.skid.hierarchy_turns = wqm_wbc::HierarchyTurns::Levels;
        }
        let (mut ctrl, mut q, mut v) = common::started(&robot, mode, s, &q0);
        let mut tau = vec![0.0; 22];
        let mut k = 0u64;
        let mut counts = (0usize, 0usize);
        group.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                common::sway(k, &q0, &mut q, &mut v);
                let m = Measurement { t_s: 0.002 * k as f64, q: &q, v: &v, wheel_contact: &contact };
                black_box(ctrl.control(&m, &command, &mut tau));
                counts.0 += ctrl.status().direct_qps;
                counts.1 += ctrl.status().qps;
            })
        });
        // A bench the command line's filter left out has not ticked: nothing to check.
        if k == 0 {
            continue;
        }
        // The bench measures what its name says.
        let st = ctrl.status();
        assert_eq!(st.skidding, name.contains("_sliding"), "{name}: skidding {}", st.skidding);
        assert!(st.fallback.is_none(), "{name}: {:?}", st.fallback);
        // Standing, nothing binds: every QP solved directly. Sliding, a torque limit binds on
        // part of the sway: there the direct solve is tried, declined, and Clarabel solves.
        let (direct, qps) = counts;
        eprintln!("{name}: {direct} of {qps} QPs solved directly");
        if clarabel {
            assert_eq!(direct, 0, "{name}");
        } else if !name.contains("_sliding") {
            assert_eq!(direct, qps, "{name}: {st:?}");
        }
    }
    group.finish();
}

criterion_group!(benches_group, benches);
criterion_main!(benches_group);
