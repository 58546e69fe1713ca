//! The kinematic check on the reference plans of tests/fixtures/plans.

use std::path::PathBuf;

use scenes::program::{Limits, evaluate};
use scenes::{ContactPlan, SceneLibrary, Task, TaskId};
use solver::ik::{Report, Settings, check};

fn fixture(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/plans")
        .join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn task(id: &str) -> Task {
    SceneLibrary::builtin()
        .expect("builtin scenes")
        .task(&TaskId::parse(id).expect("id"))
        .expect("task")
}

fn run(id: &str, file: &str) -> (ContactPlan, Report) {
    let t = task(id);
    let (plan, _) =
        evaluate(&t.scene, &fixture(file), &Limits::default()).expect("the fixture runs");
    let model = robots::g1::model();
    let report = check(&t.scene, &model, &plan, &Settings::default());
    eprintln!(
        "{id} {file}: feasible {} prefix {}/{} iterations {} solves {} in {:.2} s\n  {}",
        report.feasible,
        report.prefix,
        report.modes,
        report.iterations,
        report.solves,
        report.solve_time,
        report.feedback
    );
    (plan, report)
}

#[test]
fn parkour_pick_place_2_reference_plan_is_feasible() {
    let (_, r) = run(
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
    );
    assert!(r.feasible, "{}", r.feedback);
}

/// The intent of the scene: table_tall cannot be served from the floor.
#[test]
fn parkour_pick_place_2_from_the_floor_fails_at_the_place() {
    let (plan, r) = run(
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2_from_floor.py",
    );
    assert!(!r.feasible);
    assert_eq!(r.modes, plan.modes.len());
    assert_eq!(r.failed_mode, Some(9), "{}", r.feedback);
    assert_eq!(r.prefix, 9);
    assert!(
        r.feedback
            .starts_with("IK infeasible at mode 9 (of 11); mode 0 is the scene's initial state."),
        "{}",
        r.feedback
    );
    let cause = r.cause.expect("a cause");
    assert!(
        cause.amount > 0.05,
        "the failure is not marginal: {cause:?}"
    );
}
