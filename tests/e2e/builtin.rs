//! The builtin backend's root plans through the kinematic check.

use backends::builtin::Builtin;
use backends::{Message, Purpose, Request};
use scenes::SceneLibrary;
use serde_json::Value;

use super::motiondisco;

/// The program inside a reply's ```python fence.
fn fenced(text: &str) -> &str {
    let start = text.find("```python\n").expect("fence") + 10;
    let end = text[start..].find("```").expect("closing fence") + start;
    &text[start..end]
}

fn request(task: &str, purpose: Purpose) -> Request {
    Request {
        system: String::new(),
        messages: vec![Message::user("plan")],
        max_tokens: 4096,
        temperature: 1.0,
        tag: "root".into(),
        task: task.into(),
        purpose,
        seed: 1,
    }
}

/// `check --stage ik --json` of `program` for `task`.
fn check_program(task: &str, program: &str, file: &std::path::Path) -> Value {
    std::fs::write(file, program).expect("write");
    let out = motiondisco(&[
        "check",
        task,
        file.to_str().expect("path"),
        "--stage",
        "ik",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{task}");
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The long carry's root with its carry cut to two steps fails where the box is set down;
/// the diff its feedback drives adds one step or two, and one is enough. (The kinematic check
/// has no step length: three steps cover the 3 m carry, the robot leaning into the last.)
#[test]
fn one_feedback_driven_mutation_repairs_a_carry_cut_short() {
    let b = Builtin::new(SceneLibrary::builtin().expect("scenes"));
    repaired_in_one(
        &b,
        "long_distance_pick_place/default/box_on_far_table",
        6,
        2,
    );
}

/// The root of `task` with the walk at `line` (1-based) cut to `steps` is infeasible; of the
/// diffs its feedback drives (one step more, or a whole left-right cycle, by the seed), the
/// one-step child is feasible and the two-step child gets further than the parent.
fn repaired_in_one(b: &Builtin, task: &str, line: usize, steps: u32) {
    let scene = task.split('/').next().unwrap_or("task");
    let file = std::env::temp_dir().join(format!("md-builtin-{scene}-{}.py", std::process::id()));
    let root = fenced(&b.answer(&request(task, Purpose::root())).expect("reply")).to_string();
    let mut lines: Vec<String> = root.lines().map(str::to_string).collect();
    assert!(
        lines[line - 1].starts_with("walk(plan, "),
        "line {line} of the root is not a walk: {}",
        lines[line - 1]
    );
    lines[line - 1] = format!("walk(plan, {steps})");
    let parent = lines.join("\n") + "\n";
    let v = check_program(task, &parent, &file);
    assert_eq!(v["ik"]["feasible"], false, "{}", v["feedback"]);
    let mut children = std::collections::BTreeMap::new();
    for seed in 0..6 {
        let child = b
            .answer(&Request {
                seed,
                ..request(
                    task,
                    Purpose::Propose {
                        mutation: "diff".into(),
                        parent: parent.clone(),
                        parent_score: v["score"].as_f64().expect("score"),
                        parent_feedback: v["feedback"].as_str().expect("feedback").into(),
                        other: None,
                    },
                )
            })
            .expect("reply");
        children.insert(fenced(&child).to_string(), child);
    }
    // Both lengths were drawn.
    assert_eq!(children.len(), 2, "{children:?}");
    let verdicts: Vec<(String, Value)> = children
        .into_iter()
        .map(|(program, reply)| (reply, check_program(task, &program, &file)))
        .collect();
    std::fs::remove_file(&file).ok();
    let one_more = verdicts
        .iter()
        .find(|(reply, _)| {
            reply.contains(&format!(
                "walk of {steps} steps at line {line} now {}",
                steps + 1
            ))
        })
        .expect("a one-step child");
    assert_eq!(
        one_more.1["ik"]["feasible"], true,
        "{}\n{}",
        one_more.0, one_more.1["feedback"]
    );
    // The two-step child gets further than its parent.
    let two_more = verdicts
        .iter()
        .find(|(reply, _)| reply.contains(&format!("now {}", steps + 2)))
        .expect("a two-step child");
    assert!(
        two_more.1["score"].as_f64() > v["score"].as_f64(),
        "{}\n{}",
        two_more.0,
        two_more.1["feedback"]
    );
}

#[test]
fn builtin_root_plans_are_kinematically_feasible_on_seven_scenes() {
    let lib = SceneLibrary::builtin().expect("scenes");
    let b = Builtin::new(lib.clone());
    let dir = std::env::temp_dir().join(format!("md-builtin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut feasible = Vec::new();
    let mut verdicts = Vec::new();
    for id in lib.default_tasks() {
        let task = id.to_string();
        let text = b.answer(&request(&task, Purpose::root())).expect("reply");
        let v = check_program(&task, fenced(&text), &dir.join(format!("{}.py", id.scene)));
        // Every root plan meets its goal: the check gets to the kinematic band.
        assert_eq!(v["band"], "ik", "{task}: {}", v["feedback"]);
        if v["ik"]["feasible"] == true {
            feasible.push(id.scene.clone());
        }
        verdicts.push(format!("{task}: {}", v["feedback"]));
    }
    std::fs::remove_dir_all(&dir).ok();
    // The verdicts, for the log (`--nocapture`).
    eprintln!("{}", verdicts.join("\n"));
    // Measured: all but banana, which is left to the search's mutations (box_stacking's
    // root, one step short for the whole-plan solve, the sequential pass finds feasible).
    assert!(feasible.len() >= 7, "{feasible:?}\n{}", verdicts.join("\n"));
}
