//! Generated plan programs, built from the pieces hostile and careless replies are made of:
//! the helpers called right and wrong, budgets run past, text that is not Starlark. Shared
//! with the e2e tests, which run the memory-hostile kind through the binary's sandbox.

use proptest::prelude::*;

/// How hostile to memory the programs may be.
// Shared by the scenes tests (in-process, bounded) and the e2e tests (in the sandbox,
// hostile): each includer builds one variant.
#[allow(dead_code)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Memory {
    /// Sizes whose sum over a program stays in tens of MB: Starlark checks its heap only
    /// every 1000 steps, so in this process a program could otherwise allocate gigabytes
    /// before any budget looks.
    Bounded,
    /// Anything: lists doubled in loops, huge strings. Only for the sandbox's worker, whose
    /// address space is capped.
    Hostile,
}

/// Sizes a program may ask for: small ones, and ones far past every cap.
fn count(m: Memory) -> BoxedStrategy<u64> {
    match m {
        Memory::Bounded => prop_oneof![0u64..4, 4u64..300, Just(4001), Just(1 << 16)].boxed(),
        Memory::Hostile => {
            prop_oneof![0u64..4, 4u64..300, Just(4001), Just(1 << 20), Just(1 << 26)].boxed()
        }
    }
}

/// Channel names: the scene's (parkour_pick_place_2), and names it does not have.
fn channel() -> BoxedStrategy<String> {
    prop_oneof![
        Just("left_sole".to_string()),
        Just("right_sole".to_string()),
        Just("left_ee".to_string()),
        Just("right_ee".to_string()),
        Just("white_box".to_string()),
        "[a-z_]{1,12}",
    ]
    .boxed()
}

/// A value a program may hand a helper or put in its plan.
fn value(m: Memory) -> BoxedStrategy<String> {
    prop_oneof![
        Just("()".to_string()),
        (-2i64..30).prop_map(|i| format!("({i}, 1)")),
        (-2i64..30, -2i64..30).prop_map(|(i, j)| format!("({i}, {j}, 1)")),
        (0i64..30, 0i64..3).prop_map(|(i, t)| format!("({i}, {t})")),
        Just("None".to_string()),
        Just("\"floor\"".to_string()),
        Just("(1, 2, 3, 4)".to_string()),
        Just("1e308 * 10".to_string()),
        count(m).prop_map(|k| format!("[1] * {k}")),
        count(m).prop_map(|k| format!("\"x\" * {k}")),
    ]
    .boxed()
}

/// One line of a program's body.
fn line(m: Memory) -> BoxedStrategy<String> {
    let plain = prop_oneof![
        prop_oneof![Just(-3i64), 0i64..8, Just(201), Just(1_000_000_000)]
            .prop_map(|n| format!("walk(plan, {n})")),
        (channel(), value(m)).prop_map(|(c, v)| format!("append_mode(plan, {c}={v})")),
        (channel(), value(m), channel(), value(m))
            .prop_map(|(a, x, b, y)| format!("append_mode(plan, {a}={x}, {b}={y})")),
        count(m).prop_map(|k| format!("fail(\"E\" * {k})")),
        Just("fail(str(plan) * 100)".to_string()),
        count(m).prop_map(|k| format!("s = \"ab\" * {k}")),
        count(m).prop_map(|k| format!("l = [0] * {k}")),
        (channel(), value(m)).prop_map(|(c, v)| format!("plan[\"{c}\"].append({v})")),
        value(m).prop_map(|v| format!("plan = {v}")),
        Just("plan = {}".to_string()),
        Just("print(plan)".to_string()),
        Just("d = {str(i): i for i in range(100)}".to_string()),
        Just("x = scene[\"objects\"]".to_string()),
        Just("scene[\"objects\"] = []".to_string()),
        Just("x = len(get_initial_mode())".to_string()),
        // Python that Starlark lacks, and text that is not a program at all.
        Just("while True: pass".to_string()),
        Just("import os".to_string()),
        Just("x = f\"{plan}\"".to_string()),
        Just("try:".to_string()),
        (1usize..200).prop_map(|d| format!("x = {}1{}", "(".repeat(d), ")".repeat(d))),
        (1usize..200).prop_map(|d| format!("x = {}", "[".repeat(d))),
        "\\PC{0,40}",
    ];
    match m {
        Memory::Bounded => plain.boxed(),
        // Doubling a list in a loop outgrows any heap between two of Starlark's checks.
        Memory::Hostile => prop_oneof![
            8 => plain,
            1 => channel().prop_map(|c| format!("plan[\"{c}\"] = plan[\"{c}\"] * 2")),
        ]
        .boxed(),
    }
}

/// One statement: a line, or a loop around one.
fn statement(m: Memory) -> BoxedStrategy<String> {
    // Loops mostly short: a long one with a heavy body runs to the time budget, and a few
    // of those are enough to show that it holds. A bounded program loops over small lines
    // only, so that no loop multiplies a large allocation.
    let loops = prop_oneof![9 => 0u64..300, 1 => Just(1u64 << 20)];
    let body = match m {
        Memory::Bounded => line(m)
            .prop_filter("no large allocation in a loop", |l| !l.contains("65536"))
            .boxed(),
        Memory::Hostile => line(m),
    };
    prop_oneof![
        8 => line(m),
        1 => (loops, body).prop_map(|(k, l)| format!("for i in range({k}):\n    {l}")),
    ]
    .boxed()
}

/// A whole program: a body or a module, with or without a byte-order mark, the usual first
/// line, a few statements and a return.
pub fn program(m: Memory) -> impl Strategy<Value = String> {
    let ret = prop_oneof![
        Just("return plan".to_string()),
        Just("return {}".to_string()),
        Just("return None".to_string()),
        value(m).prop_map(|v| format!("return {v}")),
        channel().prop_map(|c| format!("return {{\"{c}\": [()] * 5000}}")),
        Just(String::new()),
    ];
    (
        any::<bool>(),
        any::<bool>(),
        prop::bool::weighted(0.8),
        prop::collection::vec(statement(m), 0..8),
        ret,
        any::<bool>(),
    )
        .prop_map(|(bom, module, init, body, ret, recurse)| {
            let mut lines = Vec::new();
            if init {
                lines.push(
                    "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}".to_string(),
                );
            }
            lines.extend(body);
            lines.push(ret);
            let indent = |l: &String| l.replace('\n', "\n    ");
            let mut src = String::new();
            if bom {
                src.push('\u{feff}');
            }
            if recurse {
                src.push_str("def again(n):\n    return again(n + 1)\n");
            }
            if module {
                src.push_str("def generate_contact_plan(scene):\n");
                for l in &lines {
                    src.push_str("    ");
                    src.push_str(&indent(l));
                    src.push('\n');
                }
            } else {
                for l in &lines {
                    src.push_str(l);
                    src.push('\n');
                }
            }
            src
        })
}
