//! The planner prompt (paper appendix A.1): the project's own prose carrying the paper's
//! facts, then the task's data lines in the paper's exact format.

use std::fmt::Write;

use scenes::geometry::Shape;
use scenes::scene::{ChannelKind, Target};
use scenes::{ContactValue, Task};

/// Role, notation, rules, language subset, helpers, patterns, reasoning, order, format, feedback.
pub const PREAMBLE: &str = include_str!("prompt/preamble.txt");

/// Fixed decimals, never printing `-0.00`.
fn fixed(x: f64, digits: usize) -> String {
    let s = format!("{x:.digits$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Whether `x` is a whole number of `step`s (to a nanometre-scale tolerance: scene values
/// go through f64 arithmetic when a variation moves them).
fn on_step(x: f64, step: f64) -> bool {
    let n = x / step;
    (n - n.round()).abs() < 1e-6
}

/// A position in metres to the millimetre, in the paper's style: whole centimetres with two
/// decimals (`-1.00`, `0.77`), others with three (`0.155`, `-0.712`), so that a variation's
/// jitter shows and no value prints 16 digits.
fn length(x: f64) -> String {
    fixed(x, if on_step(x, 0.01) { 2 } else { 3 })
}

/// A size (half-extent) in metres as Python prints a float, to the millimetre; a size the
/// scene states to the tenth of a millimetre (the paper's box, 0.1325) prints as stated.
fn size(x: f64) -> String {
    let s = fixed(x, if on_step(x, 1e-4) { 4 } else { 3 });
    let s = s.trim_end_matches('0');
    if s.ends_with('.') {
        format!("{s}0")
    } else {
        s.to_string()
    }
}

/// An angle given in radians, printed in degrees to 0.1 deg.
fn degrees(rad: f64) -> String {
    fixed(rad.to_degrees(), 1)
}

fn xyz2(v: [f64; 3]) -> String {
    format!("[{}, {}, {}]", length(v[0]), length(v[1]), length(v[2]))
}

/// The goal line of one required channel, in the paper's format.
pub fn goal_line(name: &str, v: &ContactValue) -> String {
    match *v {
        ContactValue::Free => format!("\"{name}\": final entry must be ()  (free)"),
        ContactValue::Env { env_id } => {
            format!(
                "\"{name}\": final entry must be ({env_id}, 1)  (env_id={env_id}, contact_type=1)"
            )
        }
        ContactValue::Object { self_id, env_id } => format!(
            "\"{name}\": final entry must be ({self_id}, {env_id}, 1)  (self_id={self_id}, env_id={env_id}, contact_type=1)"
        ),
    }
}

/// The task-specific part of the prompt: task, goals, geometry, ID table, channels, mode 0.
pub fn task_section(task: &Task) -> String {
    let scene = &task.scene;
    let goal = task.goal();
    let mut s = String::new();
    let _ = writeln!(s, "# ---- Active task: {} ----\n", task.id);
    let _ = writeln!(s, "{}\n", goal.text);

    let _ = writeln!(s, "# Discrete contact goal");
    let _ = writeln!(s, "The FINAL mode of your contact_mode_seq must satisfy:");
    for g in &goal.discrete {
        let _ = writeln!(
            s,
            "{}",
            goal_line(&scene.channels[g.channel].name, &g.value)
        );
    }
    let _ = writeln!(
        s,
        "\nMatching only some of these channels still earns credit inside the discrete-goal\n\
         band: k of N matched gives goal progress k/N. The kinematic check and the\n\
         trajectory optimisation run only when ALL of them match; that full match is what\n\
         moves a plan up to the next band.\n"
    );

    let _ = writeln!(s, "# Continuous cost term");
    if goal.targets.is_empty() {
        let _ = writeln!(s, "This task has no continuous target.\n");
    } else {
        let _ = writeln!(
            s,
            "These targets shape the motion once the kinematic check passes and the\n\
             trajectory optimisation runs: the closer a plan's final state comes to them,\n\
             the lower its optimisation cost (constraint residuals plus jerk), and the\n\
             higher it scores inside the optimisation band.\n"
        );
        if let Some(n) = &goal.continuous_name {
            let _ = writeln!(s, "(goal: {n})\n");
        }
        for t in &goal.targets {
            match t {
                Target::ObjectXyz { object, xyz } => {
                    let _ = writeln!(
                        s,
                        "  - object '{}' final xyz should be near ({}, {}, {})",
                        scene.objects[*object].name,
                        fixed(xyz[0], 3),
                        fixed(xyz[1], 3),
                        fixed(xyz[2], 3)
                    );
                }
                Target::BaseXy { xy } => {
                    let _ = writeln!(
                        s,
                        "  - robot base final xy should be near ({}, {})",
                        fixed(xy[0], 3),
                        fixed(xy[1], 3)
                    );
                }
            }
        }
        s.push('\n');
    }

    let _ = writeln!(s, "# ---- Scene geometry ----\n");
    let _ = writeln!(
        s,
        "The scene's initial geometry (xyz in meters, size in meters):"
    );
    let _ = writeln!(s, "  robot base: xyz={}", xyz2(scene.robot.base_xyz));
    for o in &scene.objects {
        let size: Vec<String> = match o.shape {
            Shape::Floor { half } => half.iter().map(|x| size(*x)).collect(),
            Shape::Box { half } => half.iter().map(|x| size(*x)).collect(),
        };
        let _ = writeln!(
            s,
            "  {} ({}): xyz={} size=[{}]",
            o.name,
            if o.is_movable() { "movable" } else { "fixed" },
            xyz2(o.xyz),
            size.join(", ")
        );
    }
    if scene.robot.base_yaw != 0.0 {
        let _ = writeln!(
            s,
            "  robot base yaw: {} deg (0 faces +x, positive turns toward +y)",
            degrees(scene.robot.base_yaw)
        );
    }

    let _ = writeln!(s, "\n# ---- Active scene surface IDs ----\n");
    let _ = writeln!(
        s,
        "Every contact tuple uses IDs from TWO separate spaces:\n\n  \
         env_id  (global feature index, used in EVERY tuple as the env_id)\n  \
         self_id (per-object feature index, used only in object channels)\n\n\
         The IDs of the active scene:\n"
    );
    for o in &scene.objects {
        let _ = writeln!(s, "  {}:", o.name);
        for f in scene
            .features
            .iter()
            .filter(|f| scene.objects[f.object].name == o.name)
        {
            let _ = writeln!(
                s,
                "    env_id {:<3} = {}  (self_id {})  [{}]",
                f.env_id,
                f.name,
                f.self_id,
                f.face.tag()
            );
        }
    }
    let _ = writeln!(
        s,
        "\nThe tag after each row is the face's direction in the object's own frame\n\
         (`top` / `bottom` / `front` / `back` / `left` / `right`). It tells you which\n\
         self_id to use: `bottom` is the face that rests on a horizontal surface, `top`\n\
         carries whatever is stacked on it, and opposite faces (`front`/`back` or\n\
         `left`/`right`) are the natural pair for a two-EE grasp.\n"
    );
    let mut required: Vec<String> = ["left_ee", "right_ee", "left_sole", "right_sole"]
        .iter()
        .map(|c| format!("\"{c}\""))
        .collect();
    let movable: Vec<String> = scene
        .channels
        .iter()
        .filter(|c| matches!(c.kind, ChannelKind::Object(_)))
        .map(|c| format!("\"{}\"", c.name))
        .collect();
    required.extend(movable.iter().cloned());
    let _ = writeln!(s, "Required channels: {}\n", required.join(", "));
    let _ = writeln!(
        s,
        "EE/sole entries are (env_id, contact_type); object entries are\n\
         (self_id, env_id, contact_type); () always means \"free\".\n\
         contact_type = 1 (unilateral) is the only value supported.\n"
    );
    let _ = writeln!(s, "The scene's compiled initial mode (this is mode 0):\n");
    let _ = writeln!(s, "    contact_mode_seq = {{");
    let init = scene.initial_mode();
    let width = scene
        .channels
        .iter()
        .map(|c| c.name.len() + 2)
        .max()
        .unwrap_or(0);
    for (c, v) in scene.channels.iter().zip(&init.values) {
        let key = format!("'{}'", c.name);
        let _ = writeln!(s, "        {key:<width$}: [{v}],");
    }
    let _ = writeln!(s, "    }}\n");
    let _ = writeln!(
        s,
        "Movable objects (each needs its own channel): {}",
        movable.join(", ")
    );
    s.push_str("============================================================\n");
    s
}

/// The whole planner prompt for a task.
pub fn render(task: &Task) -> String {
    format!("{PREAMBLE}\n{}", task_section(task))
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::{SceneLibrary, TaskId};

    /// The paper's data lines (appendix A.1) for parkour_pick_place_2/default/place_box_on_table.
    const PAPER_LINES: &str = r#"# ---- Active task: parkour_pick_place_2/default/place_box_on_table ----
"white_box": final entry must be (6, 8, 1)  (self_id=6, env_id=8, contact_type=1)
(goal: box_on_table)
  - object 'white_box' final xyz should be near (0.700, 0.000, 1.265)
  robot base: xyz=[-1.00, 0.00, 0.77]
  floor (fixed): xyz=[0.00, 0.00, 0.00] size=[1.5, 0.7]
  table_short (fixed): xyz=[0.00, 0.00, 0.36] size=[0.35, 0.7, 0.365]
  table_tall (fixed): xyz=[0.80, 0.00, 0.56] size=[0.395, 0.395, 0.565]
  white_box (movable): xyz=[-0.70, 0.00, 0.14] size=[0.1325, 0.1275, 0.135]
  floor:
    env_id 1   = floor_feat1  (self_id 1)  [top]
  table_short:
    env_id 2   = table_short_feat1  (self_id 1)  [top]
    env_id 3   = table_short_feat2  (self_id 2)  [left]
    env_id 4   = table_short_feat3  (self_id 3)  [front]
    env_id 5   = table_short_feat4  (self_id 4)  [right]
    env_id 6   = table_short_feat5  (self_id 5)  [back]
    env_id 7   = table_short_feat6  (self_id 6)  [bottom]
  table_tall:
    env_id 8   = table_tall_feat1  (self_id 1)  [top]
    env_id 9   = table_tall_feat2  (self_id 2)  [left]
    env_id 10  = table_tall_feat3  (self_id 3)  [front]
    env_id 11  = table_tall_feat4  (self_id 4)  [right]
    env_id 12  = table_tall_feat5  (self_id 5)  [back]
    env_id 13  = table_tall_feat6  (self_id 6)  [bottom]
  white_box:
    env_id 14  = white_box_feat1  (self_id 1)  [top]
    env_id 15  = white_box_feat2  (self_id 2)  [left]
    env_id 16  = white_box_feat3  (self_id 3)  [front]
    env_id 17  = white_box_feat4  (self_id 4)  [right]
    env_id 18  = white_box_feat5  (self_id 5)  [back]
    env_id 19  = white_box_feat6  (self_id 6)  [bottom]
Required channels: "left_ee", "right_ee", "left_sole", "right_sole", "white_box"
    contact_mode_seq = {
        'left_sole' : [(1, 1)],
        'right_sole': [(1, 1)],
        'left_ee'   : [()],
        'right_ee'  : [()],
        'white_box' : [(6, 1, 1)],
    }
Movable objects (each needs its own channel): "white_box""#;

    /// The lines of a prompt that carry task data (as opposed to prose).
    fn data_lines(text: &str) -> Vec<String> {
        let is_data = |l: &str| {
            l.starts_with("# ---- Active task: ")
                || l.contains("\": final entry must be ")
                || l.starts_with("(goal: ")
                || l.starts_with("  - object '")
                || l.starts_with("  - robot base final")
                || l.starts_with("  robot base: ")
                || l.contains(" (fixed): xyz=")
                || l.contains(" (movable): xyz=")
                || l.starts_with("    env_id ")
                || (l.starts_with("  ")
                    && !l.starts_with("   ")
                    && l.ends_with(':')
                    && l.trim()
                        .trim_end_matches(':')
                        .chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'))
                || l.starts_with("Required channels: ")
                || l.starts_with("    contact_mode_seq = {")
                || l.starts_with("        '")
                || l == "    }"
                || l.starts_with("Movable objects ")
        };
        text.lines()
            .filter(|l| is_data(l))
            .map(|l| l.trim_end().to_string())
            .collect()
    }

    fn ppp2() -> Task {
        let lib = SceneLibrary::builtin().unwrap();
        lib.task(&TaskId::parse("parkour_pick_place_2/default/place_box_on_table").unwrap())
            .unwrap()
    }

    #[test]
    fn data_lines_equal_the_papers() {
        let ours = data_lines(&render(&ppp2()));
        let paper: Vec<String> = PAPER_LINES.lines().map(str::to_string).collect();
        assert_eq!(ours, paper);
    }

    /// Where the paper source is present, compare with its verbatim block. CI always has
    /// ../shared and requires it (MOTIONDISCO_REQUIRE_SHARED=1); elsewhere a missing source
    /// is said on the terminal (`eprintln!` would be captured and never shown).
    #[test]
    fn data_lines_equal_the_paper_source_when_present() {
        use std::io::Write;
        let tex = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/paper/motiondisco.tex");
        let Ok(text) = std::fs::read_to_string(&tex) else {
            assert!(
                std::env::var("MOTIONDISCO_REQUIRE_SHARED").as_deref() != Ok("1"),
                "MOTIONDISCO_REQUIRE_SHARED=1 but the paper source {} is missing",
                tex.display()
            );
            let _ = writeln!(std::io::stderr(), "skipped: {} not present", tex.display());
            return;
        };
        let start = text
            .find("# ---- Active task:")
            .expect("the paper has the task block");
        let end = start
            + text[start..]
                .find("\\end{verbatim}")
                .expect("the block ends");
        let paper = data_lines(&text[start..end]);
        assert_eq!(
            paper.len(),
            41,
            "the filter finds every data line of the paper"
        );
        assert_eq!(data_lines(&render(&ppp2())), paper);
    }

    #[test]
    fn the_prose_carries_the_papers_facts() {
        let p = render(&ppp2());
        for fact in [
            "get_initial_mode()",
            "walk(plan, n_steps)",
            "append_mode(plan, **channel_updates)",
            "right foot first",
            "0.8 m",
            "0.4 m",
            "STRAIGHT LINE",
            "DOUBLE SUPPORT",
            "IK infeasible at mode 5 (of 8); mode 0 is the scene's initial state.",
            "while loops",
            "f-strings",
            "try/except",
            "classes",
            "imports",
            "Planning order",
            "Output format",
        ] {
            assert!(
                p.contains(fact) || p.to_lowercase().contains(&fact.to_lowercase()),
                "prompt lacks {fact:?}"
            );
        }
    }

    /// On a seeded variation every position, size and the base yaw is jittered off the
    /// file's round numbers: lengths print to the millimetre (at most three decimals, within
    /// half a millimetre of the scene's value) and the yaw in degrees to 0.1 deg (within
    /// 0.05 deg).
    #[test]
    fn a_variation_prints_lengths_to_the_millimetre_and_angles_to_a_tenth_of_a_degree() {
        let lib = SceneLibrary::builtin().unwrap();
        let task = lib
            .task(&TaskId::parse("parkour_pick_place_2/v1/place_box_on_table").unwrap())
            .unwrap();
        let scene = &task.scene;
        let text = render(&task);
        let numbers = |line: &str, key: &str| -> Vec<String> {
            let at = line.find(key).map(|i| i + key.len()).expect("key");
            let end = line[at..].find(']').expect("list end") + at;
            line[at..end].split(", ").map(str::to_string).collect()
        };
        let decimals = |n: &str| n.split('.').nth(1).map_or(0, str::len);
        let mut checked = 0;
        let mut jittered = 0;
        for o in &scene.objects {
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("  {} (", o.name)))
                .expect("object line");
            let half = o.shape.half_extents();
            let printed = numbers(line, "xyz=[")
                .into_iter()
                .zip(o.xyz)
                .chain(numbers(line, "size=[").into_iter().zip(half));
            for (p, x) in printed {
                assert!(decimals(&p) <= 3, "{line}: {p}");
                let v: f64 = p.parse().expect("a number");
                assert!((v - x).abs() <= 5e-4 + 1e-12, "{line}: {p} for {x}");
                jittered += usize::from(!on_step(x, 1e-4));
                checked += 1;
            }
        }
        // The draw moved values off the file's grid: the rounding was exercised.
        assert!(jittered > 0 && checked > 0, "{jittered} of {checked}");
        let yaw = text
            .lines()
            .find_map(|l| l.strip_prefix("  robot base yaw: "))
            .expect("a yawed base prints its yaw");
        let deg = yaw.split(' ').next().unwrap();
        assert!(decimals(deg) == 1, "{yaw}");
        let v: f64 = deg.parse().unwrap();
        assert!(
            (v - scene.robot.base_yaw.to_degrees()).abs() <= 0.05 + 1e-9,
            "{yaw}"
        );
    }

    #[test]
    fn floats_print_like_python() {
        assert_eq!(size(1.5), "1.5");
        assert_eq!(size(-0.0), "0.0");
        assert_eq!(fixed(-0.0001, 2), "0.00");
        assert_eq!(fixed(-1.0, 2), "-1.00");
        assert_eq!(
            (size(2.0), size(0.1325), size(0.13634987)),
            ("2.0".into(), "0.1325".into(), "0.136".into())
        );
    }
}
