//! Scene files, ID spaces, loader validation, variations, static rules and plan programs.

use scenes::contact::{ContactPlan, ContactValue, Mode, ModeSource};
use scenes::geometry::Face;
use scenes::program::{ErrorKind, Limits, evaluate};
use scenes::scene::support_of;
use scenes::{SceneLibrary, Task, TaskId, parse_scene, rules};

// In a folder of its own, so that Cargo does not build it as a second test binary.
#[path = "hostile/mod.rs"]
mod hostile;

fn lib() -> SceneLibrary {
    SceneLibrary::builtin().expect("the builtin scenes load")
}

fn task(id: &str) -> Task {
    lib().task(&TaskId::parse(id).unwrap()).unwrap()
}

const PPP2: &str = "parkour_pick_place_2/default/place_box_on_table";

#[test]
fn all_eight_scenes_load_with_their_features() {
    let lib = lib();
    let counts: Vec<(String, usize, usize)> = lib
        .scenes()
        .map(|s| (s.name.clone(), s.features.len(), s.channels.len()))
        .collect();
    assert_eq!(
        counts,
        [
            ("banana".to_string(), 1 + 6 * 5, 6),
            ("box_stacking".to_string(), 1 + 6 * 3, 7),
            ("climb_table_box".to_string(), 1 + 6 * 2, 5),
            ("long_distance_pick_place".to_string(), 1 + 6 * 2, 5),
            ("move_through_clutter".to_string(), 2 + 6 * 4, 6),
            ("parkour_pick_place_1".to_string(), 1 + 6 * 3, 5),
            ("parkour_pick_place_2".to_string(), 1 + 6 * 3, 5),
            ("under_table_pick_place".to_string(), 1 + 6 * 6, 5),
        ]
    );
}

#[test]
fn parkour_2_ids_equal_the_papers_table() {
    let s = task(PPP2).scene;
    let want = [
        ("floor", 1, &["top"][..]),
        (
            "table_short",
            2,
            &["top", "left", "front", "right", "back", "bottom"][..],
        ),
        (
            "table_tall",
            8,
            &["top", "left", "front", "right", "back", "bottom"][..],
        ),
        (
            "white_box",
            14,
            &["top", "left", "front", "right", "back", "bottom"][..],
        ),
    ];
    for (name, first, faces) in want {
        for (k, tag) in faces.iter().enumerate() {
            let f = s.feature(first + k as u32).unwrap();
            assert_eq!(s.objects[f.object].name, name);
            assert_eq!(f.self_id, k as u32 + 1);
            assert_eq!(f.face.tag(), *tag);
            assert_eq!(f.name, format!("{name}_feat{}", k + 1));
        }
    }
    assert_eq!(s.feature(4).unwrap().name, "table_short_feat3");
    assert_eq!(s.feature(4).unwrap().face, Face::Front);
    assert!(s.feature(20).is_none());
    // Paper: soles (1,1); EEs (); white_box (6, 1, 1).
    let init = s.initial_mode();
    assert_eq!(
        init.values,
        [
            ContactValue::Env { env_id: 1 },
            ContactValue::Env { env_id: 1 },
            ContactValue::Free,
            ContactValue::Free,
            ContactValue::Object {
                self_id: 6,
                env_id: 1
            }
        ]
    );
    assert_eq!(
        task(PPP2).goal().discrete[0].value,
        ContactValue::Object {
            self_id: 6,
            env_id: 8
        }
    );
}

#[test]
fn every_movable_object_rests_on_its_intended_support() {
    let lib = lib();
    let expect = [
        ("banana", "box", "floor"),
        ("banana", "banana", "shelf"),
        ("box_stacking", "box_c", "floor"),
        ("move_through_clutter", "box_2", "floor"),
        ("under_table_pick_place", "box", "floor"),
    ];
    for (scene, obj, support) in expect {
        let s = lib.scene(scene).unwrap();
        let i = s.object_index(obj).unwrap();
        let j = support_of(&s.objects, i).unwrap();
        assert_eq!(s.objects[j].name, support, "{scene}/{obj}");
    }
}

const MINI: &str = r#"
name = "mini"
[robot]
base_xyz = [-1.0, 0.0, 0.77]
[[object]]
name = "floor"
kind = "floor"
motion = "fixed"
xyz = [0.0, 0.0, 0.0]
size = [2.0, 2.0]
[[object]]
name = "crate"
kind = "box"
motion = "movable"
xyz = [0.5, 0.0, 0.105]
size = [0.1, 0.1, 0.1]
[[goal]]
name = "lift"
text = "Lift the crate."
[goal.final]
crate = "free"
"#;

fn load_err(text: &str) -> String {
    parse_scene("test/mini.toml", text).unwrap_err().to_string()
}

#[test]
fn the_5mm_gap_is_resting_and_6mm_is_floating() {
    assert!(parse_scene("test/mini.toml", MINI).is_ok());
    let exact = MINI.replace("xyz = [0.5, 0.0, 0.105]", "xyz = [0.5, 0.0, 0.1]");
    assert!(parse_scene("test/mini.toml", &exact).is_ok());
    let floating = MINI.replace("xyz = [0.5, 0.0, 0.105]", "xyz = [0.5, 0.0, 0.106]");
    assert_eq!(
        load_err(&floating),
        "test/mini.toml: object 'crate': field 'xyz': movable object is not resting on a support: its bottom is at z=0.0060 and the surface below it, 'floor' top, is at z=0.0000: a gap of 0.0060 m (at most 0.005 m is accepted)"
    );
}

#[test]
fn loader_errors_name_the_file_object_and_field() {
    let cases = [
        (
            MINI.replace(
                "size = [0.1, 0.1, 0.1]",
                "size = [0.1, 0.1, 0.1]\ncolour = \"red\"",
            ),
            "test/mini.toml: object 'crate': field 'colour': unknown key (expected one of: name, kind, motion, xyz, size, mass)",
        ),
        (
            MINI.replace("name = \"crate\"", "name = \"floor\""),
            "test/mini.toml: object 'floor': field 'name': duplicate object name",
        ),
        (
            MINI.replace("size = [0.1, 0.1, 0.1]", "size = [0.1, 0.0, 0.1]"),
            "test/mini.toml: object 'crate': field 'size': half-extents must be positive, found 0",
        ),
        (
            MINI.replace("size = [2.0, 2.0]", "size = [2.0]"),
            "test/mini.toml: object 'floor': field 'size': expected 2 numbers, found 1",
        ),
        (
            MINI.replace("crate = \"free\"", "box = \"free\""),
            "test/mini.toml: goal 'lift': field 'final.box': 'box' is not a channel of this scene (channels: left_sole, right_sole, left_ee, right_ee, crate)",
        ),
        (
            MINI.replace("crate = \"free\"", "crate = \"bottom on table.top\""),
            "test/mini.toml: goal 'lift': field 'final.crate': 'table' is not an object of this scene",
        ),
        (
            MINI.replace("crate = \"free\"", "left_ee = \"floor.left\""),
            "test/mini.toml: goal 'lift': field 'final.left_ee': 'floor' is a floor: its only feature is 'top'",
        ),
        (
            MINI.replace("crate = \"free\"", "crate = \"bottom on crate.top\""),
            "test/mini.toml: goal 'lift': field 'final.crate': an object cannot rest on itself",
        ),
        (
            MINI.replace("motion = \"movable\"", "motion = \"movable\"\nmass = -1.5"),
            "test/mini.toml: object 'crate': field 'mass': mass must be positive, found -1.5",
        ),
        (
            MINI.replace("motion = \"movable\"", "motion = \"loose\""),
            "test/mini.toml: object 'crate': field 'motion': 'loose' is not 'fixed' or 'movable'",
        ),
        (
            MINI.replace(
                "base_xyz = [-1.0, 0.0, 0.77]",
                "base_xyz = [-5.0, 0.0, 0.77]",
            ),
            "test/mini.toml: robot: field 'base_xyz': no surface at least 0.3 m below the base lies under (-5.000, 0.000)",
        ),
    ];
    for (text, want) in cases {
        assert_eq!(load_err(&text), want);
    }
    let intersecting = format!(
        "{MINI}\n[[object]]\nname = \"post\"\nkind = \"box\"\nmotion = \"fixed\"\nxyz = [0.55, 0.0, 0.5]\nsize = [0.1, 0.1, 0.5]\n"
    );
    assert_eq!(
        load_err(&intersecting),
        "test/mini.toml: object 'crate': field 'xyz': intersects 'post' by 0.1500 m"
    );
    assert!(load_err("name = [").starts_with("test/mini.toml: not valid TOML:"));
}

#[test]
fn variations_are_named_seeded_and_valid() {
    let lib = lib();
    let base = task(PPP2).scene;
    assert_eq!(
        base.objects,
        lib.scene("parkour_pick_place_2").unwrap().objects
    );
    let v3a = task("parkour_pick_place_2/v3/place_box_on_table").scene;
    let v3b = task("parkour_pick_place_2/v3/place_box_on_table").scene;
    let v4 = task("parkour_pick_place_2/v4/place_box_on_table").scene;
    assert_eq!(v3a, v3b);
    assert_ne!(v3a.objects, v4.objects);
    assert_ne!(v3a.objects, base.objects);
    assert_eq!(v3a.variation, "v3");
    let m = task("parkour_pick_place_2/mirror/place_box_on_table").scene;
    for (a, b) in m.objects.iter().zip(&base.objects) {
        assert_eq!(a.xyz[1], -b.xyz[1]);
    }
    // Every seeded variation of every scene re-validates, keeps movables resting on the
    // support they had, and stays within the declared ranges.
    for s in lib.scenes() {
        for n in 1..=25u64 {
            let id = TaskId::parse(&format!("{}/v{n}/{}", s.name, s.goals[0].name)).unwrap();
            let t = lib.task(&id).unwrap_or_else(|e| panic!("{id}: {e}"));
            for (i, o) in t.scene.objects.iter().enumerate() {
                if o.is_movable() {
                    let j = support_of(&t.scene.objects, i)
                        .unwrap_or_else(|| panic!("{id}: {} floats", o.name));
                    assert_eq!(
                        Some(j),
                        support_of(&s.objects, i),
                        "{id}: {} changed support",
                        o.name
                    );
                }
                let dy = (o.xyz[1].abs() - s.objects[i].xyz[1].abs()).abs();
                let r = if o.is_movable() {
                    s.ranges.movable_xy
                } else {
                    s.ranges.fixed_xy
                };
                assert!(dy <= r + 1e-9, "{id}: {} moved {dy} in y", o.name);
            }
        }
    }
    assert!(
        lib.task(&TaskId::parse("banana/v0/grasp_banana").unwrap())
            .is_err()
    );
    assert!(
        lib.task(&TaskId::parse("banana/wobble/grasp_banana").unwrap())
            .is_err()
    );
}

fn plan(task: &Task, modes: Vec<Vec<ContactValue>>) -> ContactPlan {
    let n = modes.len();
    ContactPlan {
        channels: task.scene.channels.iter().map(|c| c.name.clone()).collect(),
        modes: modes.into_iter().map(|values| Mode { values }).collect(),
        sources: vec![ModeSource::Other; n],
    }
}

#[test]
fn static_rules_report_mode_and_channel() {
    use ContactValue::{Env, Free, Object};
    let t = task(PPP2);
    let init = t.scene.initial_mode().values;
    let with = |changes: &[(usize, ContactValue)]| {
        let mut m = init.clone();
        for (c, v) in changes {
            m[*c] = *v;
        }
        m
    };
    let grasp = with(&[(2, Env { env_id: 15 }), (3, Env { env_id: 17 })]);
    let lifted = with(&[(2, Env { env_id: 15 }), (3, Env { env_id: 17 }), (4, Free)]);
    // A valid grasp-lift-place-release.
    let placed = with(&[
        (2, Env { env_id: 15 }),
        (3, Env { env_id: 17 }),
        (
            4,
            Object {
                self_id: 6,
                env_id: 2,
            },
        ),
    ]);
    let ok = plan(
        &t,
        vec![
            init.clone(),
            grasp.clone(),
            lifted.clone(),
            placed.clone(),
            with(&[(
                4,
                Object {
                    self_id: 6,
                    env_id: 2,
                },
            )]),
        ],
    );
    assert!(rules::check(&t.scene, &ok).is_empty());

    let first = |modes: Vec<Vec<ContactValue>>| {
        let v = rules::check(&t.scene, &plan(&t, modes));
        assert!(!v.is_empty());
        (v[0].rule, v[0].mode, v[0].channel.clone())
    };
    // 1: both soles free.
    assert_eq!(
        first(vec![init.clone(), with(&[(0, Free), (1, Free)])]),
        (1, 1, "left_sole".into())
    );
    // 2: releases a palm while carrying.
    assert_eq!(
        first(vec![
            init.clone(),
            grasp.clone(),
            lifted.clone(),
            with(&[(2, Free), (3, Env { env_id: 17 }), (4, Free)])
        ]),
        (2, 3, "white_box".into())
    );
    // 3: slides from one support to another without a lift.
    assert_eq!(
        first(vec![
            init.clone(),
            with(&[(
                4,
                Object {
                    self_id: 6,
                    env_id: 2
                }
            )])
        ]),
        (3, 1, "white_box".into())
    );
    // 3: rests on itself.
    assert_eq!(
        first(vec![
            init.clone(),
            grasp.clone(),
            lifted.clone(),
            with(&[
                (2, Env { env_id: 15 }),
                (3, Env { env_id: 17 }),
                (
                    4,
                    Object {
                        self_id: 6,
                        env_id: 14
                    }
                )
            ])
        ]),
        (3, 3, "white_box".into())
    );
    // 4: a self_id the box does not have.
    assert_eq!(
        first(vec![
            init.clone(),
            grasp.clone(),
            lifted.clone(),
            with(&[
                (2, Env { env_id: 15 }),
                (3, Env { env_id: 17 }),
                (
                    4,
                    Object {
                        self_id: 7,
                        env_id: 2
                    }
                )
            ])
        ]),
        (4, 3, "white_box".into())
    );
    // 5: mode 0 is not the initial mode; a mode repeats.
    assert_eq!(first(vec![grasp.clone()]), (5, 0, "left_ee".into()));
    assert_eq!(
        first(vec![init.clone(), grasp.clone(), grasp.clone()]),
        (5, 2, "left_sole".into())
    );
}

/// A program of two steps, as a body and as the module that wraps it.
fn walk_two() -> (&'static str, String) {
    let body = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\nwalk(plan, 2)\nreturn plan\n";
    let module = format!(
        "def generate_contact_plan(scene):\n{}",
        body.lines()
            .map(|l| format!("    {l}\n"))
            .collect::<String>()
    );
    (body, module)
}

#[test]
fn programs_run_as_a_body_or_a_module_and_walk_alternates_feet() {
    let t = task(PPP2);
    let (body, module) = walk_two();
    let (a, _) = evaluate(&t.scene, body, &Limits::default()).unwrap();
    let (b, _) = evaluate(&t.scene, &module, &Limits::default()).unwrap();
    assert_eq!(a.modes, b.modes);
    assert_eq!(a.len(), 5);
    let foot = |m: usize| {
        (
            a.modes[m].values[0].is_free(),
            a.modes[m].values[1].is_free(),
        )
    };
    assert_eq!(
        [foot(1), foot(2), foot(3), foot(4)],
        [(false, true), (false, false), (true, false), (false, false)]
    );
    assert_eq!(
        a.sources[3],
        ModeSource::Walk {
            line: Some(2),
            half: 2,
            steps: 2
        }
    );
    assert_eq!(
        b.sources[1],
        ModeSource::Walk {
            line: Some(3),
            half: 0,
            steps: 2
        },
        "module lines are not shifted"
    );
    // LLM habits that Starlark accepts: type annotations and print (discarded).
    let habits = "def generate_contact_plan(scene) -> dict:\n    plan: dict = get_initial_mode()\n    print(plan)\n    return plan\n";
    let (c, _) = evaluate(&t.scene, habits, &Limits::default()).unwrap();
    assert_eq!(c.len(), 1);
}

#[test]
fn program_failures_are_structured() {
    let t = task(PPP2);
    let run = |src: &str| evaluate(&t.scene, src, &Limits::default()).unwrap_err();
    let e =
        run("plan = get_initial_mode()\nscene['objects']['floor']['xyz'].append(1)\nreturn plan\n");
    assert_eq!((e.kind, e.line), (ErrorKind::Runtime, Some(2)));
    assert!(
        e.message.starts_with("the scene value is read-only"),
        "{}",
        e.message
    );
    let e = run(
        "def f(n):\n    return g(n)\ndef g(n):\n    return f(n)\ndef generate_contact_plan(scene):\n    return f(1)\n",
    );
    assert_eq!(e.kind, ErrorKind::Unsupported);
    assert_eq!(
        e.message,
        "recursion is not allowed in plan programs (f -> g -> f); use a for loop"
    );
    let e = run("plan = get_initial_mode()\n");
    assert_eq!(
        (e.kind, e.message.as_str()),
        (
            ErrorKind::Output,
            "generate_contact_plan returned None: end it with `return plan`"
        )
    );
    let e = run("plan = get_initial_mode()\nplan['left_ee'].append((3, 1))\nreturn plan\n");
    assert_eq!(e.kind, ErrorKind::Output);
    assert!(e.message.contains("different lengths"), "{}", e.message);
    let e = run("plan = get_initial_mode()\nappend_mode(plan, left_ee=(3, 2))\nreturn plan\n");
    assert_eq!(
        e.message,
        "append_mode: 'left_ee' got (3, 2): contact_type must be 1 (unilateral, the only supported type), not 2"
    );
    let e = run("plan = get_initial_mode()\nappend_mode(plan, white_box=(8, 1))\nreturn plan\n");
    assert_eq!(
        e.message,
        "append_mode: 'white_box' got (8, 1): 'white_box' is an object channel; its values are () or (self_id, env_id, 1), e.g. (6, 8, 1)"
    );
    let e = run(
        "plan = get_initial_mode()\nappend_mode(plan, right_sole=())\nwalk(plan, 1)\nreturn plan\n",
    );
    assert_eq!(e.line, Some(3));
    assert!(
        e.message
            .starts_with("walk() needs both soles planted, but right_sole is ()"),
        "{}",
        e.message
    );
}

#[test]
fn a_movable_objects_mass_is_read_or_defaults_to_2_kg() {
    let crate_mass = |text: &str| {
        let s = parse_scene("test/mini.toml", text).expect("loads");
        s.objects[s.object_index("crate").expect("crate")].mass
    };
    assert_eq!(crate_mass(MINI), scenes::load::DEFAULT_MASS);
    assert_eq!(scenes::load::DEFAULT_MASS, 2.0);
    let heavy = MINI.replace("motion = \"movable\"", "motion = \"movable\"\nmass = 5.5");
    assert_eq!(crate_mass(&heavy), 5.5);
}
