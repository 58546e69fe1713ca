//! Hostile and careless input (issue 50): byte-order marks, programs that emit huge text,
//! over-large scenes, and generated programs and scene files that must never panic, hang or
//! allocate past the caps.

mod alloc;
mod fuzz;
pub(crate) mod programs;

use scenes::load::MAX_OBJECTS;
use scenes::parse_scene;
use scenes::program::{Limits, MAX_MESSAGE_BYTES, evaluate, truncated};

use super::{MINI, PPP2, task, walk_two};

const BOM: char = '\u{feff}';

#[test]
fn a_byte_order_mark_before_a_scene_file_is_accepted() {
    let plain = parse_scene("test/mini.toml", MINI).expect("loads");
    let marked = parse_scene("test/mini.toml", &format!("{BOM}{MINI}")).expect("loads with a BOM");
    assert_eq!(plain, marked);
}

#[test]
fn a_byte_order_mark_before_a_plan_program_is_accepted() {
    let t = task(PPP2);
    let (body, module) = walk_two();
    for src in [body.to_string(), module] {
        let (plain, _) = evaluate(&t.scene, &src, &Limits::default()).expect("runs");
        let (marked, _) = evaluate(&t.scene, &format!("{BOM}{src}"), &Limits::default())
            .expect("runs with a BOM");
        assert_eq!(plain, marked, "{src}");
    }
}

#[test]
fn a_program_that_fails_with_huge_text_gets_a_message_within_the_cap() {
    let t = task(PPP2);
    let init = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\n";
    let cases = [
        // The program, with 3 MB of failure text rather than 30 (still a thousand
        // times the cap, and built well within the time budget on a loaded machine).
        "fail(\"E\" * 3000000)\n".to_string(),
        // A huge value quoted back in a helper's refusal.
        format!("{init}append_mode(plan, left_ee=[1] * 1000000)\nreturn plan\n"),
        // A huge key quoted in Starlark's own error.
        "d = {}\nreturn d[\"k\" * 5000000]\n".to_string(),
    ];
    // The cut is checked here, not the speed: a generous clock keeps a loaded machine from
    // turning these into time-budget errors.
    let l = Limits {
        wall: std::time::Duration::from_secs(60),
        ..Limits::default()
    };
    for src in &cases {
        let e = evaluate(&t.scene, src, &l).unwrap_err();
        assert!(
            e.message.len() <= MAX_MESSAGE_BYTES && e.message.ends_with("more bytes cut]"),
            "{src}: {} bytes: {}...",
            e.message.len(),
            &e.message[..e.message.len().min(200)]
        );
    }
    // The cut keeps the start of the text, which says what failed.
    let e = evaluate(&t.scene, &cases[0], &l).unwrap_err();
    assert!(e.message.contains("EEEEEEEE"), "{}", &e.message[..200]);
}

#[test]
fn a_returned_plan_longer_than_the_helpers_allow_is_refused_without_being_read() {
    let t = task(PPP2);
    let src =
        "plan = {ch: list(seq) * 1000000 for ch, seq in get_initial_mode().items()}\nreturn plan\n";
    let e = evaluate(&t.scene, src, &Limits::default()).unwrap_err();
    assert_eq!(e.kind, scenes::program::ErrorKind::Output);
    assert!(e.message.contains("1000000 modes"), "{}", e.message);
}

/// A scene of a floor and `n - 1` movable boxes in rows, 0.5 m apart, resting on it, with a
/// goal that lifts the first box.
pub(crate) fn crowded(n: usize) -> String {
    let mut s = String::from(
        "name = \"crowded\"\n[robot]\nbase_xyz = [-1.0, 0.0, 0.77]\n[[object]]\nname = \"floor\"\nkind = \"floor\"\nmotion = \"fixed\"\nxyz = [0.0, 0.0, 0.0]\nsize = [100.0, 100.0]\n",
    );
    for k in 1..n {
        let (x, y) = (1.0 + 0.5 * (k % 50) as f64, -12.0 + 0.5 * (k / 50) as f64);
        s.push_str(&format!(
            "[[object]]\nname = \"box{k}\"\nkind = \"box\"\nmotion = \"movable\"\nxyz = [{x}, {y}, 0.1]\nsize = [0.1, 0.1, 0.1]\n"
        ));
    }
    s.push_str("[[goal]]\nname = \"lift\"\ntext = \"Lift the first box.\"\n[goal.final]\nbox1 = \"free\"\n");
    s
}

#[test]
fn a_scene_past_the_object_cap_gets_its_own_error_naming_the_file_and_field() {
    // The 3000 objects.
    let e = parse_scene("test/crowded.toml", &crowded(3000)).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("object"));
    let text = e.to_string();
    assert!(
        text.starts_with("test/crowded.toml:") && text.contains(&format!("at most {MAX_OBJECTS}")),
        "{text}"
    );
}

#[test]
fn a_scene_at_the_object_cap_leaves_the_program_its_whole_budget() {
    let scene = parse_scene("test/crowded.toml", &crowded(MAX_OBJECTS)).expect("loads at the cap");
    assert_eq!(scene.objects.len(), MAX_OBJECTS);
    // A short program: copying the initial mode and two steps take a few hundred steps of
    // the budget's millions, whatever the scene's size.
    let src = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\nwalk(plan, 2)\nreturn plan\n";
    let (plan, info) = evaluate(&scene, src, &Limits::default()).expect("runs within budget");
    assert_eq!(plan.len(), 5);
    // The scene's set-up is not the program's: its steps do not grow with the scene.
    let small = parse_scene("test/crowded.toml", &crowded(2)).expect("loads");
    let (_, few) = evaluate(&small, src, &Limits::default()).expect("runs");
    assert!(
        info.steps <= few.steps + 2 * MAX_OBJECTS as u64,
        "{} steps at the cap, {} with one box",
        info.steps,
        few.steps
    );
}

/// Cut text never exceeds the cap, keeps a prefix of the original and says it was cut;
/// text within the cap is unchanged.
#[test]
fn truncation_stays_within_the_cap_and_marks_the_cut() {
    use proptest::prelude::*;
    fuzz::run(2000, ("\\PC{0,300}", 0usize..400), |(text, max)| {
        let out = truncated(&text, max);
        if text.len() <= max {
            prop_assert_eq!(out.as_ref(), text.as_str());
        } else {
            prop_assert!(out.len() <= max, "{} > {}", out.len(), max);
            let kept = out.rsplit_once(" [... ").map_or(out.as_ref(), |(k, _)| k);
            prop_assert!(text.starts_with(kept));
            // Below 64 bytes the mark may not fit; the text is then only cut.
            if max >= 64 {
                let cut_mark = format!(" [... {} more bytes cut]", text.len() - kept.len());
                prop_assert!(out.ends_with(&cut_mark), "{}", out);
            }
        }
        Ok(())
    });
}
