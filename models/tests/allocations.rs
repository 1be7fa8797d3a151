//! No algorithm allocates after `Data::new`: a counting global allocator around one control
//! tick's worth of model work (and every other algorithm).
// The counting allocator must implement the unsafe GlobalAlloc trait; it only forwards to System.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{DVector, Matrix6xX};
use wqm_models::*;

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

#[test]
fn a_control_tick_of_model_work_does_not_allocate() {
    let robot = Robot::wqm().unwrap();
    let model = &robot.model;
    let mut data = Data::new(model);
    let q = robot.pose_q("stand").unwrap();
    let v = DVector::from_fn(model.nv(), |i, _| 0.1 * (i as f64).sin());
    let a = DVector::from_fn(model.nv(), |i, _| 0.2 * (i as f64).cos());
    let mut q_next = q.clone();
    let mut dq = DVector::zeros(model.nv());
    let mut jac = Matrix6xX::zeros(model.nv());
    let frames: Vec<usize> = std::iter::once(robot.ids.ee_frame).chain(robot.ids.wheel_centers.iter().copied()).collect();

    let before = allocations();
    let mut checksum = 0.0;
    for _ in 0..3 {
        compute_all_terms(model, &mut data, &q, &v).unwrap();
        for &f in &frames {
            frame_jacobian(model, &data, f, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
            checksum += jac[(0, 0)];
            checksum += frame_classical_acceleration(model, &data, f, ReferenceFrame::LocalWorldAligned).linear.x;
            checksum += frame_velocity(model, &data, f, ReferenceFrame::Local).angular.y;
        }
        checksum += rnea(model, &mut data, &q, &v, &a).unwrap()[0];
        checksum += crba(model, &mut data, &q).unwrap()[(0, 0)];
        checksum += nonlinear_effects(model, &mut data, &q, &v).unwrap()[0];
        checksum += generalized_gravity(model, &mut data, &q).unwrap()[0];
        checksum += center_of_mass(model, &mut data, &q).unwrap().z;
        checksum += jacobian_center_of_mass(model, &mut data, &q).unwrap()[(0, 0)];
        checksum += kinetic_energy(model, &mut data, &q, &v).unwrap();
        integrate(model, &q, &v, 0.002, &mut q_next).unwrap();
        difference(model, &q, &q_next, &mut dq).unwrap();
        checksum += dq[0];
    }
    let after = allocations();
    assert!(checksum.is_finite());
    // The counter sees allocations at all.
    let probe = std::hint::black_box(Box::new(checksum));
    assert!(allocations() > after && *probe == checksum);
    assert_eq!(after - before, 0, "the algorithms allocated {} times", after - before);
}
