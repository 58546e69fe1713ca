//! `check --stage ik`: the kinematic check through the binary.

use serde_json::Value;

use crate::{PPP2, fixture, motiondisco, run_json};

fn check_ik(file: &str) -> Value {
    check_ik_with(file, &[])
}

/// `check PPP2 FILE --stage ik --json` plus `extra` arguments: the JSON verdict.
fn check_ik_with(file: &str, extra: &[&str]) -> Value {
    check_task(PPP2, file, extra)
}

/// `check TASK FILE --stage ik --json` plus `extra` arguments: the JSON verdict (exit 0).
fn check_task(task: &str, file: &str, extra: &[&str]) -> Value {
    let p = fixture(file);
    let mut args = vec![
        "check",
        task,
        p.to_str().unwrap(),
        "--stage",
        "ik",
        "--json",
    ];
    args.extend_from_slice(extra);
    run_json(&args)
}

#[test]
fn reference_plan_is_kinematically_feasible() {
    let v = check_ik("parkour_pick_place_2.py");
    assert_eq!(v["band"], "ik");
    assert_eq!(v["score"], 2.0);
    let ik = &v["ik"];
    assert_eq!(
        (
            ik["feasible"].as_bool(),
            ik["prefix"].as_u64(),
            ik["modes"].as_u64()
        ),
        (Some(true), Some(17), Some(17))
    );
    assert!(ik["failed_mode"].is_null() && ik["cause"].is_null());
    assert_eq!(ik["knots"], 33);
    // Each QP factors its KKT matrix for its start and once per iteration: more often than
    // there are QPs.
    let (qps, factors) = (ik["iterations"].as_u64(), ik["factorisations"].as_u64());
    assert!(
        matches!((qps, factors), (Some(q), Some(f)) if q > 0 && f > q),
        "{ik}"
    );
    assert!(v["timing_ms"]["ik"].as_f64().unwrap() > 0.0);
}

#[test]
fn placing_from_the_floor_fails_at_the_place_with_its_cause() {
    let v = check_ik("parkour_pick_place_2_from_floor.py");
    let ik = &v["ik"];
    assert_eq!(
        (
            ik["feasible"].as_bool(),
            ik["failed_mode"].as_u64(),
            ik["prefix"].as_u64()
        ),
        (Some(false), Some(9), Some(9))
    );
    // Score 1 + K̂/K.
    assert!((v["score"].as_f64().unwrap() - (1.0 + 9.0 / 11.0)).abs() < 1e-12);
    let feedback = v["feedback"].as_str().unwrap();
    assert!(feedback.starts_with("band ik (score 1.82): IK infeasible at mode 9 (of 11); mode 0 is the scene's initial state."), "{feedback}");
    assert_eq!(ik["cause"]["channel"], "white_box", "{}", ik["cause"]);
    assert_eq!(ik["cause"]["feature"], "table_tall top (env_id 8)");
    assert!(
        feedback.contains("(mode 9 comes from append_mode at line 10)"),
        "{feedback}"
    );
}

#[test]
fn stage_rules_leaves_ik_null() {
    let p = fixture("parkour_pick_place_2.py");
    let out = motiondisco(&["check", PPP2, p.to_str().unwrap(), "--json"]);
    let v: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["ik"].is_null() && v["timing_ms"]["ik"].is_null());
}

/// climb_table_box's intent skipped: the climb without the box stops in the goal band, where
/// the kinematic check does not run.
#[test]
fn climbing_without_the_box_stops_at_the_goal() {
    let v = check_task(
        "climb_table_box/default/on_table_with_box",
        "climb_table_box_without_box.py",
        &[],
    );
    assert_eq!(v["band"], "goal");
    assert!((v["score"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
    assert!(v["ik"].is_null());
    assert!(
        v["feedback"]
            .as_str()
            .unwrap()
            .contains("\"box\": final entry must be (6, 2, 1)")
    );
}

/// box_stacking's intent skipped (order matters): box_c first, then box_b lifted from under
/// it, which static rule 3 refuses before the kinematic check.
#[test]
fn stacking_in_the_wrong_order_breaks_rule_3() {
    let v = check_task(
        "box_stacking/default/stack_three",
        "box_stacking_wrong_order.py",
        &[],
    );
    assert_eq!(v["band"], "rules");
    assert_eq!(
        (
            v["violations"][0]["rule"].as_u64(),
            v["violations"][0]["mode"].as_u64()
        ),
        (Some(3), Some(20))
    );
    assert!(v["ik"].is_null());
}

/// A path under the system temp dir unique to this test process.
fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("motiondisco-e2e-{}-{name}", std::process::id()))
}

#[test]
fn knots_file_holds_the_solution_in_robot_fk_form() {
    let file = temp_path("knots.json");
    let verdict = check_ik_with(
        "parkour_pick_place_2.py",
        &["--knots", file.to_str().unwrap()],
    );
    let text = std::fs::read_to_string(&file).expect("the knots file is written");
    let _ = std::fs::remove_file(&file);
    let v: Value = serde_json::from_str(&text).expect("the knots file is JSON");
    let knots = v["knots"].as_array().expect("a knot list");
    assert_eq!(Some(knots.len() as u64), verdict["ik"]["knots"].as_u64());
    assert_eq!(v["feasible"], true);

    let model = robots::g1::model();
    for (i, k) in knots.iter().enumerate() {
        let c = &k["config"];
        let quat: Vec<f64> = serde_json::from_value(c["base_quat_wxyz"].clone()).unwrap();
        let norm = quat.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(
            (norm - 1.0).abs() < 1e-9,
            "knot {i}: quaternion norm {norm}"
        );
        let joints = c["joint_pos"].as_object().unwrap();
        assert_eq!(joints.len(), model.njoints());
        for j in 0..model.njoints() {
            let x = joints[&model.joint_names[j]].as_f64().unwrap();
            assert!(
                x >= model.lower[j] - 1e-9 && x <= model.upper[j] + 1e-9,
                "knot {i}: {} = {x} outside [{}, {}]",
                model.joint_names[j],
                model.lower[j],
                model.upper[j]
            );
        }
    }
    // Knot 0 is the scene's start: the base over (-1.0, 0.0).
    let start = &knots[0]["config"]["base_pos"];
    assert!(
        (start[0].as_f64().unwrap() + 1.0).abs() < 2e-3 && start[1].as_f64().unwrap().abs() < 2e-3,
        "{start}"
    );
    // At the last knot the box rests on table_tall: top 1.125 + the 5 mm gap + half height
    // 0.135, its footprint inside the top (centre 0.80, 0; half 0.395).
    let last = knots.last().unwrap();
    let xyz = &last["objects"]["white_box"]["xyz"];
    let (x, y, z) = (
        xyz[0].as_f64().unwrap(),
        xyz[1].as_f64().unwrap(),
        xyz[2].as_f64().unwrap(),
    );
    assert!((z - 1.265).abs() < 2e-3, "box z {z}");
    assert!(
        (x - 0.80).abs() <= 0.395 - 0.1325 && y.abs() <= 0.395 - 0.1275,
        "box xy {x} {y}"
    );

    // Each knot's config is a `robot fk --q` file: the pelvis lands on base_pos.
    let q = temp_path("q.json");
    std::fs::write(&q, last["config"].to_string()).unwrap();
    let fk = motiondisco(&["robot", "fk", "--q", q.to_str().unwrap(), "--json"]);
    let _ = std::fs::remove_file(&q);
    assert_eq!(
        fk.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&fk.stderr)
    );
    let fk: Value = serde_json::from_slice(&fk.stdout).unwrap();
    let pelvis = &fk["links"]["pelvis"]["pos"];
    for d in 0..3 {
        let (a, b) = (
            pelvis[d].as_f64().unwrap(),
            last["config"]["base_pos"][d].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-12, "pelvis {pelvis} vs base_pos");
    }
}

#[test]
fn knots_without_the_ik_stage_is_bad_input_and_writes_nothing() {
    let file = temp_path("no-knots.json");
    let p = fixture("parkour_pick_place_2.py");
    let out = motiondisco(&[
        "check",
        PPP2,
        p.to_str().unwrap(),
        "--knots",
        file.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--knots needs --stage ik"));
    assert!(!file.exists());
}

/// `--upto K` checks modes 0..K alone, with the JSON shape of the whole check: on the plan
/// that fails at mode 9 (placing on table_tall from the floor), modes 0..8 are feasible and
/// modes 0..9 fail at mode 9, the mode the whole check names.
#[test]
fn upto_checks_the_prefix_and_agrees_with_the_whole_check() {
    let file = "parkour_pick_place_2_from_floor.py";
    let whole = check_ik(file);
    let k = whole["ik"]["failed_mode"].as_u64().expect("the plan fails");
    let before = check_ik_with(file, &["--upto", &(k - 1).to_string()]);
    let ik = &before["ik"];
    assert_eq!(before["upto"].as_u64(), Some(k - 1));
    assert_eq!(
        (
            ik["feasible"].as_bool(),
            ik["modes"].as_u64(),
            ik["prefix"].as_u64()
        ),
        (Some(true), Some(k), Some(k)),
        "{ik}"
    );
    assert!(ik["failed_mode"].is_null() && ik["cause"].is_null());
    assert_eq!(
        (before["band"].as_str(), before["score"].as_f64()),
        (Some("ik"), Some(2.0))
    );
    // The knots of modes 0..k-1 only: a switch per boundary and an interior knot per mode.
    assert_eq!(ik["knots"].as_u64(), Some(2 * k - 1));
    let at = check_ik_with(file, &["--upto", &k.to_string()]);
    let ik = &at["ik"];
    assert_eq!(
        (
            ik["feasible"].as_bool(),
            ik["modes"].as_u64(),
            ik["failed_mode"].as_u64(),
            ik["prefix"].as_u64()
        ),
        (Some(false), Some(k + 1), Some(k), Some(k)),
        "{ik}"
    );
    assert_eq!(ik["cause"]["channel"], whole["ik"]["cause"]["channel"]);
}

/// Without the goal gate: the climb that leaves the box behind stops in the goal band, yet
/// `--upto 0` runs the kinematic check on its initial mode.
#[test]
fn upto_runs_the_check_on_a_plan_that_misses_the_goal() {
    let v = check_task(
        "climb_table_box/default/on_table_with_box",
        "climb_table_box_without_box.py",
        &["--upto", "0"],
    );
    assert_eq!(v["band"], "ik", "{v}");
    assert_eq!(
        (v["ik"]["feasible"].as_bool(), v["ik"]["modes"].as_u64()),
        (Some(true), Some(1)),
        "{v}"
    );
    // The goal progress is still the whole plan's.
    assert!((v["goal_progress"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
}

/// K past the plan's last mode, or `--upto` without the kinematic stage, is bad input: exit 2
/// with a message naming the flag, and no verdict on stdout.
#[test]
fn upto_out_of_range_or_without_the_ik_stage_is_bad_input() {
    let p = fixture("parkour_pick_place_2.py");
    let p = p.to_str().unwrap();
    for (args, says) in [
        (
            vec!["check", PPP2, p, "--stage", "ik", "--upto", "17", "--json"],
            "--upto 17: the plan has 17 modes",
        ),
        (
            vec!["check", PPP2, p, "--upto", "3", "--json"],
            "--upto needs --stage ik",
        ),
        (
            vec!["check", PPP2, p, "--stage", "to", "--upto", "3"],
            "--upto needs --stage ik",
        ),
    ] {
        let out = motiondisco(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}
