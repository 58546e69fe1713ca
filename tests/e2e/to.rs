//! `check --stage to` and `search --stage to`: the trajectory optimisation through the binary.

use std::path::Path;

use crate::{PPP2, fixture, run_json};

const STEP: &str = "step_forward/default/stand_forward";

fn scenes_dir() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/scenes")
        .to_string_lossy()
        .into_owned()
}

#[test]
fn two_steps_reach_the_valid_band_with_the_cost_of_eq_3() {
    let scenes = scenes_dir();
    let p = fixture("step_forward.py");
    let v = run_json(&[
        "--scenes",
        &scenes,
        "check",
        STEP,
        p.to_str().unwrap(),
        "--stage",
        "to",
        "--json",
    ]);
    assert_eq!(v["band"], "valid", "{}", v["feedback"]);
    let to = &v["to"];
    assert_eq!(to["converged"], true);
    let (cost, residual, jerk) = (
        to["cost"].as_f64().unwrap(),
        to["residual"].as_f64().unwrap(),
        to["jerk"].as_f64().unwrap(),
    );
    assert!((cost - residual - jerk).abs() < 1e-9 && jerk > 0.0 && residual >= 0.0);
    // DESIGN.md section 7: 2 + 1/(1 + J/J_ref), J_ref = 10.
    let score = v["score"].as_f64().unwrap();
    assert!((score - (2.0 + 1.0 / (1.0 + cost / 10.0))).abs() < 1e-12);
    // Five modes of four knots each, and the end.
    assert_eq!(to["knots"], 21);
    let durations: Vec<f64> = to["durations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_f64().unwrap())
        .collect();
    assert_eq!(durations.len(), 5);
    assert!(
        durations.iter().all(|d| (0.2..=3.0).contains(d)),
        "{durations:?}"
    );
    let total: f64 = durations.iter().sum();
    assert_eq!(
        to["frames"].as_u64().unwrap(),
        (total * 50.0 + 1e-9).floor() as u64 + 1
    );
    assert!(to["max_violation"].as_f64().unwrap() <= 2e-3);
    assert!(v["timing_ms"]["to"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_kinematically_infeasible_plan_never_reaches_the_to() {
    let p = fixture("parkour_pick_place_2_from_floor.py");
    let v = run_json(&[
        "check",
        PPP2,
        p.to_str().unwrap(),
        "--stage",
        "to",
        "--json",
    ]);
    assert_eq!(v["band"], "ik");
    assert_eq!(v["ik"]["feasible"], false);
    assert!(v["to"].is_null() && v["timing_ms"]["to"].is_null());
}

#[test]
fn a_search_to_the_to_stage_finds_valid_nodes_and_their_costs() {
    let scenes = scenes_dir();
    let dir = std::env::temp_dir().join(format!("motiondisco-to-search-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let v = run_json(&[
        "--scenes",
        &scenes,
        "search",
        STEP,
        "--backend",
        "builtin",
        "--budget",
        "4",
        "--stage",
        "to",
        "--json",
        "--out",
        dir.to_str().unwrap(),
    ]);
    std::fs::remove_dir_all(&dir).ok();
    // The scene's start already meets the goal and standing still scores best, so the
    // builtin, mutating mostly that root, may run out of new programs before the budget.
    let nodes = v["nodes"].as_u64().unwrap();
    assert!((1..=4).contains(&nodes), "{v}");
    assert!(v["stop"] == "nodes" || v["stop"] == "exhausted", "{v}");
    assert!(v["valid"].as_u64().unwrap() >= 1, "{v}");
    assert!(v["best_score"].as_f64().unwrap() > 2.0);
    assert!(v["best_cost"].as_f64().is_some() && v["first_valid_s"].as_f64().is_some());
}

/// With the builtin backend the first child of a PPP2 search, the builtin's step-up template,
/// is valid: a one-node budget makes the first batch that one proposal, so the search runs
/// one whole-plan TO and stops on its node budget.
#[test]
#[ignore = "slow: a whole-plan TO of PPP2 through the binary, 483 s in the test build, run by bench/slow-tests"]
fn the_builtin_searchs_first_ppp2_child_is_valid() {
    let dir = std::env::temp_dir().join(format!("motiondisco-ppp2-valid-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let d = dir.to_str().unwrap();
    let v = run_json(&[
        "search",
        super::PPP2,
        "--backend",
        "builtin",
        "--budget",
        "1",
        "--seed",
        "0",
        "--stage",
        "to",
        "--json",
        "--out",
        d,
    ]);
    assert_eq!(v["stop"], "nodes", "{v}");
    assert_eq!(
        (v["nodes"].as_u64(), v["valid"].as_u64()),
        (Some(1), Some(1)),
        "{v}"
    );
    let first = v["first_valid_node"].as_u64().expect("a first valid node");
    let rows = datasets::nodes::read_summary(
        &dir.join("meta/nodes/parkour_pick_place_2.default.place_box_on_table.s0.parquet"),
    )
    .expect("nodes table");
    std::fs::remove_dir_all(&dir).ok();
    // The two roots (one per island), then the one evaluated child.
    let evaluated: Vec<_> = rows.iter().filter(|r| r.evaluated()).collect();
    assert_eq!(evaluated.len(), 1, "{rows:?}");
    let r = evaluated[0];
    assert_eq!(r.node_id, first, "{r:?}");
    assert_eq!(r.band, "valid", "{r:?}");
    // Valid scores lie above the ik band's top (2).
    assert!(r.score > 2.0, "{r:?}");
    assert!(v["best_cost"].as_f64().is_some_and(f64::is_finite), "{v}");
}
