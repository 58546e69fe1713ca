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

#[test]
fn one_feedback_driven_mutation_repairs_the_box_stacking_plan() {
    let b = Builtin::new(SceneLibrary::builtin().expect("scenes"));
    repaired_in_one(&b, "box_stacking/default/stack_three");
}

/// The root of `task` is infeasible one step short; of the diffs its feedback drives (one
/// step more, or a whole left-right cycle, by the seed), the one-step child is feasible.
fn repaired_in_one(b: &Builtin, task: &str) {
    let scene = task.split('/').next().unwrap_or("task");
    let file = std::env::temp_dir().join(format!("md-builtin-{scene}-{}.py", std::process::id()));
    let parent = fenced(&b.answer(&request(task, Purpose::root())).expect("reply")).to_string();
    let v = check_program(task, &parent, &file);
    // The root stops one step short of box_b, reached with the palms twisted.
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
        .find(|(reply, _)| reply.contains("walk of 2 steps at line 3 now 3"))
        .expect("a one-step child");
    assert_eq!(
        one_more.1["ik"]["feasible"], true,
        "{}\n{}",
        one_more.0, one_more.1["feedback"]
    );
    // The two-step child gets further than its parent, to the second box.
    let two_more = verdicts
        .iter()
        .find(|(reply, _)| reply.contains("now 4"))
        .expect("a two-step child");
    assert!(
        two_more.1["score"].as_f64() > v["score"].as_f64(),
        "{}\n{}",
        two_more.0,
        two_more.1["feedback"]
    );
}

#[test]
fn builtin_root_plans_are_kinematically_feasible_on_six_scenes() {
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
    // Measured: parkour_pick_place_1/2, climb_table_box, long_distance_pick_place,
    // move_through_clutter and under_table_pick_place; banana and box_stacking are left to
    // the search's mutations.
    assert!(feasible.len() >= 6, "{feasible:?}\n{}", verdicts.join("\n"));
}
