//! After warm-up, a control tick allocates nothing in our own code: the formulation stages
//! allocate nothing, and a whole weighted tick allocates exactly what its one Clarabel solve
//! allocates (Clarabel allocates internally; the count is printed for the note).
// The counting allocator must implement the unsafe GlobalAlloc trait; it only forwards to System.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{DVector, Vector3};
use wqm_models::{Controller, EeCommand, Measurement, PhaseVariable, Robot, SE3};
use wqm_wbc::formulation::{add_objective, fill_physics, PhysicsRows, TaskRows, Wqp};
use wqm_wbc::kinematics::TickData;
use wqm_wbc::plan::Planner;
use wqm_wbc::skid::Skid;
use wqm_wbc::tasks::{fill_task, Structure, TaskConstants, TaskInput, TaskKind};
use wqm_wbc::{Layout as QpLayout, Mode, WbcController, WbcSettings};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

fn setup() -> (Robot, DVector<f64>, DVector<f64>, EeCommand) {
    let robot = Robot::wqm().unwrap();
    let q = robot.pose_q("stand").unwrap();
    let mut v = DVector::zeros(robot.model.nv());
    v[0] = 0.05;
    v[20] = 0.3;
    let target = SE3::new(nalgebra::Matrix3::identity(), Vector3::new(0.8, 0.1, 0.8));
    (robot, q, v, EeCommand { world_from_target: target, eps_ref: 0.3 })
}

#[test]
fn the_formulation_stages_allocate_nothing() {
    let (robot, q, v, command) = setup();
    let s = WbcSettings::default();
    let st = Structure::new(&robot);
    let phys = QpLayout::new(robot.model.nv(), 4, 0);
    let with_slacks = QpLayout::new(robot.model.nv(), 4, 22);
    let mut rows = TaskRows::new(&robot, &st, &phys);
    let constants = TaskConstants::new(&robot).unwrap();
    let mut tick = TickData::new(&robot).unwrap();
    let mut planner = Planner::new(s.drive.clone(), s.ee.clone(), PhaseVariable::from_arm_span(0.65));
    let prow = PhysicsRows::new(&with_slacks, &robot, s.contact.cone, 0);
    let mut a = nalgebra::DMatrix::zeros(prow.counts.m(), with_slacks.n());
    let mut b = DVector::zeros(prow.counts.m());
    let mut p = nalgebra::DMatrix::zeros(with_slacks.n(), with_slacks.n());
    let mut qv = DVector::zeros(with_slacks.n());
    let contact = [true; 4];
    let mut skid = Skid::new(4);
    // Targets in front (rolling) and behind, pointing backward (a turn: the wheels slide).
    let behind = EeCommand {
        world_from_target: SE3::new(wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, 3.0)), Vector3::new(-3.0, 0.0, 0.8)),
        eps_ref: 6.0,
    };
    let mut run = |t: f64| {
        tick.update(&robot, &q, &v, &contact).unwrap();
        let command = if t < 0.02 { command } else { behind };
        let refs = planner.update(t, &tick.base.world_from_frame, &command, Some(0.0));
        skid.update(&robot, &s.skid, &tick, &refs, planner.plan());
        let inp = TaskInput { robot: &robot, settings: &s, tick: &tick, refs: &refs, constants: &constants, layout: &phys, skid: &skid };
        for kind in TaskKind::ALL {
            let r0 = rows.range[kind as usize].start;
            fill_task(kind, &inp, r0, &mut rows.a, &mut rows.b);
        }
        p.fill(0.0);
        for kind in TaskKind::ALL {
            add_objective(&rows, kind, 1.0, &mut p, &mut qv);
        }
        fill_physics(&robot, &s, &tick, &skid, &with_slacks, &prow, None, &mut a, &mut b);
        skid.sliding
    };
    run(0.0);
    let before = allocations();
    let mut slid = 0;
    for k in 1..20 {
        slid += run(0.002 * k as f64) as usize;
    }
    assert_eq!(allocations() - before, 0);
    assert!(slid > 0, "the target behind never made the wheels slide");
}

#[test]
fn a_weighted_tick_allocates_only_inside_its_clarabel_solve() {
    let (robot, q, v, command) = setup();
    let contact = [true; 4];
    // One bare solve of the weighted problem, as the controller builds it. The solver's time
    // limit is lifted: this test counts allocations, and a debug build on a loaded machine can
    // pass the default 20 ms and end a solve early (the status asserted below would then say
    // so, not the allocations).
    let mut s = WbcSettings::default();
    s.solver.time_limit_s = 10.0;
    let st = Structure::new(&robot);
    let phys = QpLayout::new(robot.model.nv(), 4, 0);
    let mut rows = TaskRows::new(&robot, &st, &phys);
    let constants = TaskConstants::new(&robot).unwrap();
    let mut tick = TickData::new(&robot).unwrap();
    tick.update(&robot, &q, &v, &contact).unwrap();
    let mut planner = Planner::new(s.drive.clone(), s.ee.clone(), PhaseVariable::from_arm_span(0.65));
    let refs = planner.update(0.0, &tick.base.world_from_frame, &command, Some(0.0));
    let skid = Skid::new(4);
    let inp = TaskInput { robot: &robot, settings: &s, tick: &tick, refs: &refs, constants: &constants, layout: &phys, skid: &skid };
    for kind in TaskKind::ALL {
        let r0 = rows.range[kind as usize].start;
        fill_task(kind, &inp, r0, &mut rows.a, &mut rows.b);
    }
    let mut wqp = Wqp::new(&robot, &s, &st, &rows);
    let weights = TaskKind::ALL.map(|k| k.weight(&s));
    wqp.solve(&robot, &s, &tick, &skid, &rows, &weights).unwrap();
    wqp.solve(&robot, &s, &tick, &skid, &rows, &weights).unwrap();
    let before = allocations();
    wqp.qp.solve().unwrap();
    let per_solve = allocations() - before;

    let mut ctrl = WbcController::new(&robot, Mode::Weighted, s.clone()).unwrap();
    let m = Measurement { t_s: 0.0, q: &q, v: &v, wheel_contact: &contact };
    ctrl.reset(&m);
    let mut tau = vec![0.0; 22];
    for k in 0..5 {
        let m = Measurement { t_s: 0.002 * k as f64, q: &q, v: &v, wheel_contact: &contact };
        ctrl.control(&m, &command, &mut tau);
    }
    let before = allocations();
    let ticks = 10;
    for k in 5..5 + ticks {
        let m = Measurement { t_s: 0.002 * k as f64, q: &q, v: &v, wheel_contact: &contact };
        assert_eq!(ctrl.control(&m, &command, &mut tau), wqm_models::ControlStatus::Ok);
    }
    let per_tick = (allocations() - before) as f64 / ticks as f64;
    eprintln!("allocations: {per_solve} per Clarabel solve, {per_tick} per weighted tick");
    assert_eq!(per_tick, per_solve as f64, "the tick allocates outside the solver");

    let mut hqp = WbcController::new(&robot, Mode::Hierarchical, s.clone()).unwrap();
    hqp.reset(&m);
    for k in 0..5 {
        let m = Measurement { t_s: 0.002 * k as f64, q: &q, v: &v, wheel_contact: &contact };
        hqp.control(&m, &command, &mut tau);
    }
    let before = allocations();
    let m = Measurement { t_s: 0.02, q: &q, v: &v, wheel_contact: &contact };
    hqp.control(&m, &command, &mut tau);
    eprintln!("allocations: {} per hierarchical tick of {} QPs", allocations() - before, hqp.status().qps);
}
