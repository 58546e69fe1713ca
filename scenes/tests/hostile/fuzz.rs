//! Generated plan programs and scene files (issue 50, item 13): thousands of inputs built from
//! the pieces hostile and careless text is made of, each of which must come back as a plan or
//! an error, never a panic or a hang, within the budgets' memory and with messages within
//! their caps. The seed is fixed, so that a run is reproducible and a failure can be replayed.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};

use scenes::load::{MAX_GOALS, MAX_OBJECTS};
use scenes::parse_scene;
use scenes::program::{Limits, MAX_MESSAGE_BYTES, evaluate};
use scenes::rules;

use super::super::{PPP2, task};
use super::alloc::peak_of;
use super::programs::{Memory, program};

/// Cases of each generator in the default set: a few seconds in a debug build. The ignored
/// tests run the 10 000 of each.
const CASES: u32 = 1000;

/// Runs `cases` inputs of `strategy` through `check`; panics with the smallest failing one.
pub(super) fn run<S: Strategy>(
    cases: u32,
    strategy: S,
    check: impl Fn(S::Value) -> Result<(), TestCaseError>,
) {
    let mut runner = TestRunner::new(Config {
        cases,
        // One seed for the whole run; the cases differ, the run does not.
        rng_seed: RngSeed::Fixed(50),
        failure_persistence: None,
        ..Config::default()
    });
    if let Err(e) = runner.run(&strategy, check) {
        panic!("{e}");
    }
}

/// The budgets of the generated programs: the defaults' shape, smaller so that the runaway
/// ones stop in milliseconds (what is checked is that they stop, not where).
fn limits() -> Limits {
    Limits {
        max_steps: 20_000,
        wall: std::time::Duration::from_millis(20),
        max_heap_bytes: 16 << 20,
        ..Limits::default()
    }
}

fn check_program(src: String) -> Result<(), TestCaseError> {
    let t = task(PPP2);
    let l = limits();
    // Memory is the sandbox worker's limit's job (see `Memory`), checked through the binary
    // in the e2e tests with the hostile kind of program.
    match evaluate(&t.scene, &src, &l) {
        Ok((plan, info)) => {
            prop_assert!(info.steps <= l.max_steps);
            prop_assert!(plan.len() <= l.max_helper_modes, "{} modes", plan.len());
            // The static rules take whatever came back.
            let _ = rules::check(&t.scene, &plan);
        }
        Err(e) => {
            prop_assert!(
                e.message.len() <= MAX_MESSAGE_BYTES,
                "{} bytes",
                e.message.len()
            );
            prop_assert!(
                !e.message.is_empty(),
                "an error says what went wrong:\n{src}"
            );
        }
    }
    Ok(())
}

#[test]
fn generated_plan_programs_give_a_plan_or_a_capped_error_within_the_budgets() {
    run(CASES, program(Memory::Bounded), check_program);
}

#[test]
#[ignore = "10 000 programs: a minute in a debug build; the slow set"]
fn ten_thousand_generated_plan_programs_give_a_plan_or_a_capped_error() {
    run(10_000, program(Memory::Bounded), check_program);
}

/// A number as a scene file may write it: ordinary, extreme, or not a number at all.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-3.0f64..3.0).prop_map(|x| format!("{x:.3}")),
        1 => prop_oneof![
            Just("0".to_string()),
            Just("-0.0".to_string()),
            Just("1e308".to_string()),
            Just("-1e308".to_string()),
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("-inf".to_string()),
            Just("9223372036854775807".to_string()),
            Just("\"1.0\"".to_string()),
            Just("true".to_string()),
            Just("[]".to_string()),
        ],
    ]
}

fn numbers() -> impl Strategy<Value = String> {
    prop::collection::vec(number(), 0..5).prop_map(|v| format!("[{}]", v.join(", ")))
}

fn name() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(vec!["floor", "crate", "table", "box_1", "shelf"])
            .prop_map(str::to_string),
        1 => prop_oneof![
            Just("left_sole".to_string()),
            Just("while".to_string()),
            Just("Box".to_string()),
            Just("".to_string()),
            "[a-z_]{1,20}",
            "\\PC{0,12}",
        ],
    ]
}

/// One `[[object]]` table, its keys right, wrong or missing.
fn object() -> impl Strategy<Value = String> {
    (
        name(),
        prop::sample::select(vec!["box", "floor", "sphere", ""]),
        prop::sample::select(vec!["fixed", "movable", "flying"]),
        numbers(),
        numbers(),
        prop::option::of(number()),
        prop::option::of("[a-z]{1,8}"),
    )
        .prop_map(|(name, kind, motion, xyz, size, mass, extra)| {
            let mut s = format!(
                "[[object]]\nname = {name:?}\nkind = {kind:?}\nmotion = {motion:?}\nxyz = {xyz}\nsize = {size}\n"
            );
            if let Some(m) = mass {
                s.push_str(&format!("mass = {m}\n"));
            }
            if let Some(k) = extra {
                s.push_str(&format!("{k} = 1\n"));
            }
            s
        })
}

/// One `[[goal]]` table naming channels and values that may or may not exist.
fn goal() -> impl Strategy<Value = String> {
    let value = prop_oneof![
        Just("free".to_string()),
        (
            name(),
            prop::sample::select(vec!["top", "bottom", "side1", "front", ""])
        )
            .prop_map(|(o, f)| format!("{o}.{f}")),
        "\\PC{0,10}",
    ];
    (
        name(),
        prop::collection::vec((name(), value), 0..4),
        prop::option::of(numbers()),
    )
        .prop_map(|(name, finals, base)| {
            let mut s = format!("[[goal]]\nname = {name:?}\ntext = \"a goal\"\n[goal.final]\n");
            for (ch, v) in finals {
                s.push_str(&format!("{ch:?} = {v:?}\n"));
            }
            if let Some(b) = base {
                s.push_str(&format!("[goal.continuous]\nname = \"c\"\nbase_xy = {b}\n"));
            }
            s
        })
}

/// Damage a careless editor or a hostile writer does to a whole file.
#[derive(Clone, Debug)]
enum Damage {
    None,
    Bom,
    Insert(usize, String),
    Cut(usize),
    DeepArray(usize),
    ManyObjects(usize),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        6 => Just(Damage::None),
        1 => Just(Damage::Bom),
        2 => (any::<usize>(), "\\PC{1,8}").prop_map(|(at, s)| Damage::Insert(at, s)),
        1 => any::<usize>().prop_map(Damage::Cut),
        1 => prop_oneof![1usize..64, Just(1000), Just(100_000)].prop_map(Damage::DeepArray),
        1 => prop_oneof![Just(MAX_OBJECTS), Just(MAX_OBJECTS + 1), Just(3000)]
            .prop_map(Damage::ManyObjects),
    ]
}

/// The byte offset at or below `at` that is a character boundary of `s`.
fn boundary(s: &str, at: usize) -> usize {
    let mut k = at % (s.len() + 1);
    while !s.is_char_boundary(k) {
        k -= 1;
    }
    k
}

fn scene_file() -> impl Strategy<Value = String> {
    (
        name(),
        numbers(),
        prop::collection::vec(object(), 0..6),
        prop::collection::vec(goal(), 0..3),
        prop::option::of((number(), number(), any::<bool>())),
        damage(),
    )
        .prop_map(|(name, base, objects, goals, ranges, damage)| {
            let mut s = format!("name = {name:?}\n[robot]\nbase_xyz = {base}\n");
            // A floor first most of the time, so that some files get past the first checks.
            s.push_str("[[object]]\nname = \"floor\"\nkind = \"floor\"\nmotion = \"fixed\"\nxyz = [0.0, 0.0, 0.0]\nsize = [2.0, 2.0]\n");
            for o in &objects {
                s.push_str(o);
            }
            if let Damage::ManyObjects(n) = damage {
                for k in 0..n {
                    s.push_str(&format!(
                        "[[object]]\nname = \"b{k}\"\nkind = \"box\"\nmotion = \"fixed\"\nxyz = [{}, {}, 0.1]\nsize = [0.1, 0.1, 0.1]\n",
                        0.5 * (k % 60) as f64,
                        0.5 * (k / 60) as f64
                    ));
                }
            }
            for g in &goals {
                s.push_str(g);
            }
            if let Some((xy, yaw, mirror)) = ranges {
                s.push_str(&format!(
                    "[variations]\nmovable_xy = {xy}\nrobot_yaw = {yaw}\nmirror_y = {mirror}\n"
                ));
            }
            match damage {
                Damage::None | Damage::ManyObjects(_) => s,
                Damage::Bom => format!("\u{feff}{s}"),
                Damage::Insert(at, text) => {
                    let k = boundary(&s, at);
                    format!("{}{text}{}", &s[..k], &s[k..])
                }
                Damage::Cut(at) => s[..boundary(&s, at)].to_string(),
                Damage::DeepArray(d) => {
                    format!("deep = {}{}\n{s}", "[".repeat(d), "]".repeat(d))
                }
            }
        })
}

fn check_scene(text: String) -> Result<(), TestCaseError> {
    let (out, peak) = peak_of(|| parse_scene("fuzz/scene.toml", &text));
    // The parsed document and the scene hold a few small records per byte of text; 64 bytes
    // of memory per byte of text and 4 MiB besides bound them many times over.
    prop_assert!(
        peak <= 64 * text.len() + (4 << 20),
        "{peak} bytes for {} bytes of text",
        text.len()
    );
    match out {
        Ok(scene) => {
            prop_assert!(scene.objects.len() <= MAX_OBJECTS);
            prop_assert!(scene.goals.len() <= MAX_GOALS);
            prop_assert!(
                scene
                    .objects
                    .iter()
                    .all(|o| o.xyz.iter().all(|x| x.is_finite()))
            );
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.starts_with("fuzz/scene.toml: "), "{m}");
            prop_assert!(!e.message.is_empty());
        }
    }
    Ok(())
}

#[test]
fn generated_scene_files_load_or_say_which_file_and_field_is_wrong() {
    run(CASES, scene_file(), check_scene);
}

#[test]
#[ignore = "10 000 scene files: a minute in a debug build; the slow set"]
fn ten_thousand_generated_scene_files_load_or_say_what_is_wrong() {
    run(10_000, scene_file(), check_scene);
}
