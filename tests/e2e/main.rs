//! End-to-end tests: run the `motiondisco` binary as a user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use serde_json::Value;

mod builtin;
mod generate;
mod hostile;
mod ik;
// The fault-injecting server of the backends' tests, here behind a whole search.
#[path = "../../backends/tests/loopback/server.rs"]
mod loopback_server;
mod operators;
#[path = "../../backends/tests/loopback/plugin_build.rs"]
mod plugin_build;
mod robot;
mod search;
mod to;

const PPP2: &str = "parkour_pick_place_2/default/place_box_on_table";
/// A hang guard, not a speed target: the budgets themselves are 0.5 s of wall time.
const HANG_GUARD: Duration = Duration::from_secs(3);

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/plans")
        .join(name)
}

fn motiondisco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(args)
        .output()
        .expect("the motiondisco binary runs")
}

/// Runs the binary with `args`, expecting exit 0 and one JSON object on stdout.
fn run_json(args: &[&str]) -> Value {
    let out = motiondisco(args);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// `check --json` on a fixture: the JSON verdict and the wall time.
fn check(task: &str, program: &Path) -> (Value, Duration) {
    let t0 = Instant::now();
    let out = motiondisco(&["check", task, program.to_str().unwrap(), "--json"]);
    let dt = t0.elapsed();
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value =
        serde_json::from_slice(&out.stdout).expect("check --json prints one JSON object");
    (v, dt)
}

fn program_error(v: &Value) -> (&str, Option<u64>, &str) {
    let e = &v["program_error"];
    (
        e["kind"].as_str().unwrap(),
        e["line"].as_u64(),
        e["message"].as_str().unwrap(),
    )
}

#[test]
fn check_json_carries_the_section_12_fields() {
    let (v, _) = check(PPP2, &fixture("parkour_pick_place_2.py"));
    for key in [
        "task",
        "score",
        "band",
        "goal_progress",
        "feedback",
        "ik",
        "to",
        "timing_ms",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["task"], PPP2);
    assert_eq!(v["band"], "goal");
    assert_eq!(v["score"], 1.0);
    assert_eq!(v["goal_progress"], 1.0);
    assert_eq!(v["modes"], 17);
    assert!(v["ik"].is_null() && v["to"].is_null());
    assert!(v["timing_ms"]["total"].as_f64().unwrap() > 0.0);
    assert_eq!(
        v["feedback"],
        "band goal (score 1.00): all 1 required channels match in the final mode of 17 modes; the kinematic check was not run (stage rules)"
    );
}

#[test]
fn plan_prints_the_expanded_sequence() {
    let out = motiondisco(&[
        "plan",
        PPP2,
        fixture("parkour_pick_place_2.py").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let seq = &v["contact_mode_seq"];
    assert_eq!(seq["white_box"][0], serde_json::json!([6, 1, 1]));
    assert_eq!(seq["white_box"][16], serde_json::json!([6, 8, 1]));
    // walk(plan, 1): right foot lifts first, then lands on the same surface.
    assert_eq!(seq["right_sole"][1], serde_json::json!([]));
    assert_eq!(seq["right_sole"][2], serde_json::json!([1, 1]));
    assert_eq!(seq["left_sole"][1], serde_json::json!([1, 1]));
    assert_eq!(v["sources"][1]["kind"], "walk");
    assert_eq!(v["sources"][1]["line"], 6);
    assert_eq!(v["sources"][3]["kind"], "append");
    assert_eq!(v["sources"][3]["line"], 7);
}

#[test]
fn one_hand_lift_breaks_rule_2() {
    let (v, _) = check(PPP2, &fixture("one_hand_lift.py"));
    assert_eq!(v["band"], "rules");
    assert_eq!(v["score"], 0.0);
    assert_eq!(v["violations"][0]["rule"], 2);
    assert_eq!(v["violations"][0]["mode"], 4);
    assert_eq!(v["violations"][0]["channel"], "white_box");
    assert_eq!(
        v["feedback"],
        "band rules (score 0): the plan (5 modes) breaks 1 static rule:\n- rule 2: mode 4, channel 'white_box': 'white_box' is lifted (-> ()) but in mode 3 left_ee is not on its faces; both EEs must be on the object before the lift (a single flat palm cannot hold it) [append_mode at line 5]"
    );
}

#[test]
fn unknown_env_id_breaks_rule_4() {
    let (v, _) = check(PPP2, &fixture("unknown_env_id.py"));
    assert_eq!(v["band"], "rules");
    assert_eq!(
        v["feedback"],
        "band rules (score 0): the plan (2 modes) breaks 1 static rule:\n- rule 4: mode 1, channel 'left_ee': env_id 99 does not exist: this scene has env_ids 1..19 [append_mode at line 3]"
    );
}

#[test]
fn wrong_channel_name_fails_at_its_line() {
    let (v, _) = check(PPP2, &fixture("wrong_channel.py"));
    assert_eq!(v["band"], "program");
    assert_eq!(
        program_error(&v),
        (
            "runtime",
            Some(4),
            "append_mode: unknown channel 'box' (channels: left_sole, right_sole, left_ee, right_ee, white_box)"
        )
    );
}

#[test]
fn lifting_a_box_that_supports_another_breaks_rule_3() {
    let (v, _) = check(
        "box_stacking/default/stack_three",
        &fixture("lift_supporting_box.py"),
    );
    assert_eq!(v["band"], "rules");
    assert_eq!(
        v["feedback"],
        "band rules (score 0): the plan (15 modes) breaks 1 static rule:\n- rule 3: mode 14, channel 'box_a': 'box_a' is lifted while 'box_b' rests on it (box_a top (env_id 2)); move 'box_b' first [append_mode at line 13]"
    );
}

#[test]
fn over_the_mode_cap_breaks_rule_6() {
    let (v, _) = check(PPP2, &fixture("over_mode_cap.py"));
    assert_eq!(v["band"], "rules");
    assert_eq!(v["violations"][0]["rule"], 6);
    assert_eq!(
        v["violations"][0]["message"],
        "the plan has 421 modes after expansion; at most 400 are allowed (use fewer walk steps or combine concurrent events into one mode)"
    );
}

#[test]
fn endless_loop_is_stopped_by_the_step_budget() {
    let (v, dt) = check(PPP2, &fixture("endless_loop.py"));
    assert!(dt < HANG_GUARD, "took {dt:?}");
    let (kind, line, message) = program_error(&v);
    assert_eq!((kind, line), ("budget", None));
    // On a loaded machine the 0.5 s wall deadline can come before the two-millionth step
    // (debug builds step slowly), in the evaluator or in the worker's watchdog: any budget
    // stops the loop, and each says which it was.
    assert!(
        message
            == "the program ran past its step budget (2000000 steps, used 2001000): an endless or very long loop? Plan programs need only a few thousand steps"
            || message.starts_with("the program ran past its time budget of 500 ms"),
        "{message}"
    );
}

#[test]
fn while_loop_gets_what_to_write_instead() {
    let (v, _) = check(PPP2, &fixture("while_loop.py"));
    assert_eq!(
        program_error(&v),
        (
            "unsupported",
            Some(3),
            "`while` loops are not available in Starlark: use a bounded `for i in range(n):` loop (with `break` to stop early)"
        )
    );
}

#[test]
fn syntax_error_names_its_line() {
    let (v, _) = check(PPP2, &fixture("syntax_error.py"));
    assert_eq!(
        program_error(&v),
        (
            "syntax",
            Some(3),
            "Parse error: unexpected keyword 'return', expected symbol ')'"
        )
    );
}

#[test]
fn huge_allocation_is_contained_by_the_worker() {
    let (v, dt) = check(PPP2, &fixture("huge_list.py"));
    assert!(dt < HANG_GUARD, "took {dt:?}");
    assert_eq!(
        program_error(&v),
        (
            "budget",
            None,
            "the program asked for more memory than the sandbox allows (512 MiB): a huge list or string such as [0] * 100000000?"
        )
    );
}

#[test]
fn nested_brackets_are_rejected_before_parsing() {
    let (v, dt) = check(PPP2, &fixture("nested_brackets.py"));
    assert!(dt < HANG_GUARD, "took {dt:?}");
    assert_eq!(
        program_error(&v),
        (
            "limit",
            Some(2),
            "brackets nest more than 32 deep (column 37); plan programs never need that"
        )
    );
}

#[test]
fn ten_megabyte_source_is_rejected_by_size() {
    let dir = std::env::temp_dir().join(format!("motiondisco-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ten_mb.py");
    let line = "append_mode(plan, left_ee=(15, 1))\n";
    let mut src = String::from("plan = get_initial_mode()\n");
    while src.len() < 10 * 1024 * 1024 {
        src.push_str(line);
    }
    std::fs::write(&path, &src).unwrap();
    let (v, dt) = check(PPP2, &path);
    std::fs::remove_dir_all(&dir).ok();
    assert!(dt < HANG_GUARD, "took {dt:?}");
    let (kind, line, msg) = program_error(&v);
    assert_eq!((kind, line), ("limit", None));
    assert_eq!(
        msg,
        format!(
            "the program is {} bytes; the limit is 65536 bytes (64 KiB). Plan programs are short: write loops instead of repeating modes",
            src.len()
        )
    );
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let out = motiondisco(&[
        "check",
        "nope/default/x",
        fixture("parkour_pick_place_2.py").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown scene 'nope'"), "{err}");
    let out = motiondisco(&["check", PPP2, "/does/not/exist.py"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/does/not/exist.py"));
    let out = motiondisco(&["check", PPP2]);
    assert_eq!(out.status.code(), Some(2));
    let out = motiondisco(&[
        "check",
        "banana/v0/grasp_banana",
        fixture("parkour_pick_place_2.py").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    // A program that fails is bad input to `plan` (it has nothing to print).
    let out = motiondisco(&["plan", PPP2, fixture("wrong_channel.py").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("wrong_channel.py: line 4: append_mode: unknown channel 'box'")
    );
}

#[test]
fn a_bad_scene_directory_names_the_file_object_and_field() {
    let dir = std::env::temp_dir().join(format!("motiondisco-scenes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/data/banana.toml"),
    )
    .unwrap();
    let broken = text.replacen("size = [0.05, 0.1, 0.04]", "size = [0.05, -0.1, 0.04]", 1);
    let path = dir.join("banana.toml");
    std::fs::write(&path, broken).unwrap();
    let out = motiondisco(&["--scenes", dir.to_str().unwrap(), "tasks"]);
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        format!(
            "motiondisco: {}: object 'banana': field 'size': half-extents must be positive, found -0.1",
            path.display()
        )
    );
}

#[test]
fn tasks_lists_the_eight_benchmark_tasks() {
    let out = motiondisco(&["tasks", "--json"]);
    assert_eq!(out.status.code(), Some(0));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let ids: Vec<&str> = v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        ids,
        [
            "banana/default/grasp_banana",
            "box_stacking/default/stack_three",
            "climb_table_box/default/on_table_with_box",
            "long_distance_pick_place/default/box_on_far_table",
            "move_through_clutter/default/reach_exit",
            "parkour_pick_place_1/default/box_on_platform",
            "parkour_pick_place_2/default/place_box_on_table",
            "under_table_pick_place/default/box_from_under_table",
        ]
    );
}

#[test]
fn prompt_prints_the_task_section() {
    let out = motiondisco(&["prompt", PPP2]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("# ---- Active task: parkour_pick_place_2/default/place_box_on_table ----")
    );
    assert!(text.contains("    env_id 8   = table_tall_feat1  (self_id 1)  [top]"));
}
