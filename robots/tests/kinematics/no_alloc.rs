//! The hot-path algorithms allocate nothing once their workspaces exist.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Matrix3xX, Matrix6xX};
use robots::{CenterOfMass, Centroidal, Data, Jacobians, ReferenceFrame, g1};

/// Counts allocations made by the current thread (tests run on parallel threads).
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
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn kinematics_calls_do_not_allocate() {
    let m = g1::model();
    let q = robots::config::nominal(&m);
    let (mut data, mut jac, mut com, mut cen) = (
        Data::new(&m),
        Jacobians::new(&m),
        CenterOfMass::new(&m),
        Centroidal::new(&m),
    );
    let mut j6 = Matrix6xX::zeros(m.nv);
    let mut j3 = Matrix3xX::zeros(m.nv);
    let v = vec![0.01; m.nv];
    let before = allocations();
    for _ in 0..10 {
        robots::forward_kinematics(&m, &mut data, &q);
        robots::compute_joint_jacobians(&m, &data, &mut jac);
        for f in 0..m.frames.len() {
            robots::frame_jacobian(&m, &data, &jac, f, ReferenceFrame::Local, &mut j6);
        }
        robots::point_jacobian(&m, &jac, 5, &data.body_pose[5].trans, &mut j3);
        robots::com_jacobian(&m, &data, &mut com);
        robots::centroidal_map(&m, &data, &mut cen);
    }
    robots::centroidal_momentum_derivative(&m, &data, &mut cen, &v);
    let during_kinematics = allocations() - before;
    let mut next = q.clone();
    let mut back = vec![0.0; m.nv];
    let before_config = allocations();
    robots::config::integrate(&m, &q, &v, &mut next);
    robots::config::difference(&m, &q, &next, &mut back);
    let _ = robots::config::integrate_base_jacobians(&v);
    let _ = robots::config::difference_base_jacobians(&q, &next);
    assert_eq!(
        allocations() - before_config,
        0,
        "integrate/difference and their Jacobians allocate"
    );
    assert_eq!(during_kinematics, 0, "the kinematics calls allocate");
    // The counter works: a workspace does allocate.
    let _ = Data::new(&m);
    assert!(allocations() > before_config);
}
