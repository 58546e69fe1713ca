//! The kinematic check on the reference plans of tests/fixtures/plans.

use std::path::PathBuf;

use robots::spatial::{Mat3, Se3, Vec3};
use scenes::program::{Limits, evaluate};
use scenes::{ChannelKind, ContactPlan, SceneLibrary, Task, TaskId};
use solver::collision::Collidable;
use solver::ik::{KnotOut, Report, Settings, check};

fn fixture(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/plans")
        .join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn task(id: &str) -> Task {
    SceneLibrary::builtin()
        .expect("builtin scenes")
        .task(&TaskId::parse(id).expect("id"))
        .expect("task")
}

/// The scene object called `name`.
fn object<'t>(t: &'t Task, name: &str) -> &'t scenes::scene::Object {
    let i = t.scene.object_index(name).expect("object");
    &t.scene.objects[i]
}

fn run(id: &str, file: &str) -> (ContactPlan, Report) {
    run_source(id, file, &fixture(file))
}

/// The contact plan that program `src` builds in `t`'s scene.
fn plan_of(t: &Task, src: &str) -> ContactPlan {
    evaluate(&t.scene, src, &Limits::default())
        .expect("the plan runs")
        .0
}

fn run_source(id: &str, file: &str, src: &str) -> (ContactPlan, Report) {
    let t = task(id);
    let plan = plan_of(&t, src);
    let model = robots::g1::model();
    let report = check(&t.scene, &model, &plan, &Settings::default());
    eprintln!(
        "{id} {file}: feasible {} prefix {}/{} iterations {} solves {} in {:.2} s\n  {}",
        report.feasible,
        report.prefix,
        report.modes,
        report.iterations,
        report.solves,
        report.solve_time,
        report.feedback
    );
    (plan, report)
}

/// A feasible reference plan: every knot's contacts re-checked independently.
fn feasible(id: &str, file: &str) -> Report {
    let (plan, r) = run(id, file);
    feasible_outcome(id, &plan, r)
}

fn feasible_outcome(id: &str, plan: &ContactPlan, r: Report) -> Report {
    assert!(r.feasible, "{}", r.feedback);
    assert_eq!(
        (r.prefix, r.modes, r.failed_mode),
        (plan.modes.len(), plan.modes.len(), None)
    );
    assert_eq!(
        r.knots.len(),
        2 * plan.modes.len() - 1,
        "a switch knot per boundary and an interior knot per mode"
    );
    verify(id, plan, &r);
    r
}

/// An intent-skipping plan: fails at `mode` with a cause of at least 5 cm.
fn fails_at(id: &str, file: &str, mode: usize) -> Report {
    let (plan, r) = run(id, file);
    assert!(!r.feasible);
    assert_eq!(r.modes, plan.modes.len());
    assert_eq!(
        (r.failed_mode, r.prefix),
        (Some(mode), mode),
        "{}",
        r.feedback
    );
    let head = format!(
        "IK infeasible at mode {mode} (of {}); mode 0 is the scene's initial state.",
        plan.modes.len()
    );
    assert!(r.feedback.starts_with(&head), "{}", r.feedback);
    let cause = r.cause.clone().expect("a cause");
    assert!(
        cause.amount > 0.05,
        "the failure is not marginal: {cause:?}"
    );
    // The knots reported are the longest feasible prefix's (the bisection probe that found
    // it): they pass the same re-check as a feasible plan's.
    let mut prefix = plan.clone();
    prefix.modes.truncate(r.prefix);
    assert_eq!(
        r.knots.len(),
        solver::ik::plan::layout(&prefix.modes).knots.len()
    );
    if r.prefix > 0 {
        verify(id, &prefix, &r);
    }
    r
}

/// Re-checks a solution from its knots alone, not the solver's rows: every sole and palm in
/// contact lies flat on its face (sole corners inside it), resting objects sit on their
/// supports, joints are within limits, every pair of shapes keeps its clearance, and each
/// contact phase holds its contact in place.
fn verify(id: &str, plan: &ContactPlan, r: &Report) {
    let t = task(id);
    let scene = &t.scene;
    let model = robots::g1::model();
    let mut data = robots::Data::new(&model);
    let layout = solver::ik::plan::layout(&plan.modes);
    // Knot 0 is the scene's start: the soles where the nominal stance at the start base puts
    // them (the solver may not begin from a stance of its own choosing).
    let mut stance = robots::config::nominal(&model);
    let [x, y, _] = scene.robot.base_xyz;
    robots::config::place_base(&mut stance, x, y, scene.robot.base_yaw);
    let mut start = robots::Data::new(&model);
    robots::forward_kinematics(&model, &mut start, &stance);
    robots::forward_kinematics(&model, &mut data, &r.knots[0].q);
    for c in model
        .contacts
        .iter()
        .filter(|c| c.channel.ends_with("_sole"))
    {
        let want = c.world_pose(&start.body_pose[c.body]).trans;
        let got = c.world_pose(&data.body_pose[c.body]).trans;
        let off = ((got.x - want.x).powi(2) + (got.y - want.y).powi(2)).sqrt();
        assert!(
            off < 3e-3,
            "knot 0: {} is {off:.3} m from the start stance",
            c.name
        );
    }
    for (k, knot) in r.knots.iter().enumerate() {
        robots::forward_kinematics(&model, &mut data, &knot.q);
        for j in 0..model.njoints() {
            let x = knot.q[model.idx_q(j)];
            assert!(
                x >= model.lower[j] - 1e-9 && x <= model.upper[j] + 1e-9,
                "knot {k}: {} = {x}",
                model.joint_names[j]
            );
        }
        for (c, ch) in scene.channels.iter().enumerate() {
            let Some(env_id) = layout.knots[k].values[c].env_id() else {
                continue;
            };
            let f = scene.feature(env_id).expect("feature");
            let obj = &scene.objects[f.object];
            // The face at this knot: fixed objects as in the scene, movable ones where the
            // knot puts them.
            let (offset, yaw) = match pose_at(knot, &obj.name) {
                Some(p) => (
                    Vec3::new(p[0] - obj.xyz[0], p[1] - obj.xyz[1], p[2] - obj.xyz[2]),
                    p[3],
                ),
                None => (Vec3::zeros(), 0.0),
            };
            let rect = obj.rect(f.face);
            let rz = solver::ik::problem::rot_z(yaw);
            let origin = Vec3::from(obj.xyz);
            let center = origin + offset + rz * (Vec3::from(rect.center) - origin);
            let (n, u, w) = (
                rz * Vec3::from(rect.normal),
                rz * Vec3::from(rect.u),
                rz * Vec3::from(rect.v),
            );
            let on_face = |p: &Vec3| {
                let d = p - center;
                d.dot(&n).abs() < 3e-3
                    && d.dot(&u).abs() <= rect.half[0] + 3e-3
                    && d.dot(&w).abs() <= rect.half[1] + 3e-3
            };
            match ch.kind {
                ChannelKind::Sole | ChannelKind::Ee => {
                    let frame = model.contact_for_channel(&ch.name).expect("contact frame");
                    let pose = frame.world_pose(&data.body_pose[frame.body]);
                    let at = scene.describe_env(env_id);
                    assert!(on_face(&pose.trans), "knot {k}: {} is not on {at}", ch.name);
                    assert!(
                        pose.rot.column(2).dot(&n) < -0.995,
                        "knot {k}: {} is not flat on {at}",
                        ch.name
                    );
                    if ch.kind == ChannelKind::Sole {
                        for p in frame.corners(&data.body_pose[frame.body]) {
                            assert!(on_face(&p), "knot {k}: a corner of {} is off {at}", ch.name);
                        }
                    }
                }
                ChannelKind::Object(o) => {
                    let p = pose_at(knot, &ch.name).expect("object pose");
                    let h = scene.objects[o].shape.half_extents();
                    let bottom = Vec3::new(p[0], p[1], p[2] - h[2] - scenes::scene::REST_GAP);
                    assert!(
                        on_face(&bottom),
                        "knot {k}: {} does not rest on {}",
                        ch.name,
                        scene.describe_env(env_id)
                    );
                }
            }
        }
    }
    // The rows hold to the solver's tolerance: a clearance to `clearance - tol`, a phase's
    // contact to `tol` per coordinate at each knot (so two knots to 2·√3·tol).
    let w = solver::ik::Weights::default();
    let tol = Settings::default().tol;
    let [scene_gap, self_gap, object_gap] = clearances(&model, scene, plan, r);
    for ((d, what), least) in [
        (scene_gap, w.clearance - tol),
        (self_gap, w.self_clearance - tol),
        (object_gap, w.clearance - tol),
    ] {
        assert!(
            d >= least - 1e-9,
            "{what}: {d:.4} m apart, at least {least} expected"
        );
    }
    let drift = drifts(&model, scene, plan, r);
    let most = 2.0 * 3f64.sqrt() * tol;
    for (name, (d, what)) in [
        ("sole position", drift.sole),
        ("sole rotation", drift.sole_rot),
        ("palm point", drift.palm),
        ("resting object", drift.rest),
    ] {
        assert!(d <= most, "{name} of {what} moves {d:.4} over its phase");
    }
}

/// The pose (x, y, z, yaw) a knot gives the movable object `name`, if it is one.
fn pose_at<'k>(knot: &'k KnotOut, name: &str) -> Option<&'k [f64; 4]> {
    knot.objects.iter().find(|(n, _)| n == name).map(|(_, p)| p)
}

/// Poses of every scene object at a knot: movable ones where the knot puts them, fixed ones
/// as in the scene, a floor as the 10 cm slab under its top.
fn object_poses(scene: &scenes::Scene, knot: &KnotOut) -> Vec<(Collidable, Se3)> {
    scene
        .objects
        .iter()
        .map(|o| {
            let h = o.shape.half_extents();
            let floor = h[2] <= 0.0;
            let half = Vec3::new(h[0], h[1], if floor { 0.05 } else { h[2] });
            let pose = match pose_at(knot, &o.name) {
                Some(p) => solver::ik::problem::object_pose(p),
                None => {
                    let dz = if floor { 0.05 } else { 0.0 };
                    let c = Vec3::new(o.xyz[0], o.xyz[1], o.xyz[2] - dz);
                    Se3::new(Mat3::identity(), c)
                }
            };
            (Collidable::cuboid(half), pose)
        })
        .collect()
}

/// parry's signed distance between two placed shapes, with no activation distance (pairs
/// over 1 m apart count as 1 m): every pair is measured, not only those the solver's rows
/// covered.
fn distance(a: &Collidable, pa: &Se3, b: &Collidable, pb: &Se3) -> f64 {
    solver::collision::proximity(a, pa, b, pb, 1.0).map_or(1.0, |p| p.distance)
}

/// The smallest clearances of a solution, measured from its knots alone: robot colliders
/// against every scene object (a contact's link and its parent excepted against the object
/// it touches, and a sole on a top face against fixed tops level with it), the model's
/// self-collision pairs, and movable objects against the rest (an object and its support
/// excepted). Each is `(distance, what)` at its worst knot.
fn clearances(
    model: &robots::Model,
    scene: &scenes::Scene,
    plan: &ContactPlan,
    r: &Report,
) -> [(f64, String); 3] {
    let mut data = robots::Data::new(model);
    let layout = solver::ik::plan::layout(&plan.modes);
    let robot: Vec<Collidable> = model
        .colliders
        .iter()
        .map(|c| Collidable::from_robot(&c.shape))
        .collect();
    let mut worst = std::array::from_fn(|_| (f64::INFINITY, String::new()));
    let mut note = |i: usize, d: f64, what: String| {
        if d < worst[i].0 {
            worst[i] = (d, what);
        }
    };
    for (k, knot) in r.knots.iter().enumerate() {
        robots::forward_kinematics(model, &mut data, &knot.q);
        let objects = object_poses(scene, knot);
        let values = &layout.knots[k].values;
        let mut excused: Vec<(usize, usize)> = Vec::new();
        let mut supports: Vec<(usize, usize)> = Vec::new();
        for (c, ch) in scene.channels.iter().enumerate() {
            let Some(f) = values[c].env_id().and_then(|e| scene.feature(e)) else {
                continue;
            };
            match ch.kind {
                ChannelKind::Object(o) => supports.push((o, f.object)),
                ChannelKind::Sole | ChannelKind::Ee => {
                    let frame = model.contact_for_channel(&ch.name).expect("contact frame");
                    let links = [frame.body, model.body_parent[frame.body]];
                    let rect = scene.objects[f.object].rect(f.face);
                    for (o, other) in scene.objects.iter().enumerate() {
                        let level = ch.kind == ChannelKind::Sole
                            && rect.normal[2] > 0.99
                            && !other.is_movable()
                            && (other.top_z() - rect.center[2]).abs() < 1e-3;
                        if o == f.object || level {
                            excused.extend(links.iter().map(|&l| (l, o)));
                        }
                    }
                }
            }
        }
        let placed: Vec<Se3> = model
            .colliders
            .iter()
            .map(|c| data.body_pose[c.body].compose(&c.placement))
            .collect();
        for (i, c) in model.colliders.iter().enumerate() {
            for (o, (shape, pose)) in objects.iter().enumerate() {
                if !excused.contains(&(c.body, o)) {
                    let d = distance(&robot[i], &placed[i], shape, pose);
                    note(
                        0,
                        d,
                        format!("knot {k}: {} – {}", c.name, scene.objects[o].name),
                    );
                }
            }
        }
        for &(i, j) in &model.collision_pairs {
            let d = distance(&robot[i], &placed[i], &robot[j], &placed[j]);
            let (a, b) = (&model.colliders[i].name, &model.colliders[j].name);
            note(1, d, format!("knot {k}: {a} – {b}"));
        }
        for (o, obj) in scene.objects.iter().enumerate() {
            for other in (0..scene.objects.len()).filter(|&x| x != o) {
                let support = supports.contains(&(o, other)) || supports.contains(&(other, o));
                if !obj.is_movable() || support || (scene.objects[other].is_movable() && other < o)
                {
                    continue;
                }
                let d = distance(
                    &objects[o].0,
                    &objects[o].1,
                    &objects[other].0,
                    &objects[other].1,
                );
                let name = &scene.objects[other].name;
                note(2, d, format!("knot {k}: {} – {name}", obj.name));
            }
        }
    }
    worst
}

/// How far each phase's contact moves over its knots, measured from the knots alone (the
/// largest over phases, with the phase's channel and first knot): a sole's pose in its
/// holder's frame (the world, or the object it stands on), as position and as rotation
/// (rad); a palm's point in its holder's frame (a palm is a point contact with a normal: its
/// turn about the normal is free); a resting object's pose in its support's frame.
struct Drift {
    sole: (f64, String),
    sole_rot: (f64, String),
    palm: (f64, String),
    rest: (f64, String),
}

fn drifts(model: &robots::Model, scene: &scenes::Scene, plan: &ContactPlan, r: &Report) -> Drift {
    let mut data = robots::Data::new(model);
    let layout = solver::ik::plan::layout(&plan.modes);
    let zero = || (0.0, String::new());
    let mut d = Drift {
        sole: zero(),
        sole_rot: zero(),
        palm: zero(),
        rest: zero(),
    };
    let bump = |slot: &mut (f64, String), x: f64, what: &str| {
        if x > slot.0 {
            *slot = (x, what.to_string());
        }
    };
    for phase in &layout.phases {
        let ch = &scene.channels[phase.channel];
        let what = format!("{} from knot {}", ch.name, phase.knots[0]);
        let Some(f) = phase.value.env_id().and_then(|e| scene.feature(e)) else {
            continue;
        };
        let holder_name = &scene.objects[f.object].name;
        // The contact's pose in its holder's frame (the world for a fixed holder), per knot.
        let mut poses: Vec<Se3> = Vec::new();
        for &k in &phase.knots {
            let knot = &r.knots[k];
            let holder =
                pose_at(knot, holder_name).map_or(Se3::IDENTITY, solver::ik::problem::object_pose);
            let world = match ch.kind {
                ChannelKind::Object(_) => {
                    solver::ik::problem::object_pose(pose_at(knot, &ch.name).expect("object pose"))
                }
                ChannelKind::Sole | ChannelKind::Ee => {
                    robots::forward_kinematics(model, &mut data, &knot.q);
                    let frame = model.contact_for_channel(&ch.name).expect("contact frame");
                    frame.world_pose(&data.body_pose[frame.body])
                }
            };
            poses.push(holder.inverse().compose(&world));
        }
        let first = &poses[0];
        for p in &poses[1..] {
            let moved = (p.trans - first.trans).norm();
            let rel = first.rot.transpose() * p.rot;
            let angle = ((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
            match ch.kind {
                ChannelKind::Sole => {
                    bump(&mut d.sole, moved, &what);
                    bump(&mut d.sole_rot, angle, &what);
                }
                ChannelKind::Ee => bump(&mut d.palm, moved, &what),
                ChannelKind::Object(_) => bump(&mut d.rest, moved.max(angle), &what),
            }
        }
    }
    d
}

/// The foot box lies flush on the floor before each lift: linearised at one witness point,
/// tilting the foot about that point looked like clearing the floor, and the first step was
/// reported infeasible ("right_foot collides with floor (0.005 m too close)").
#[test]
fn steps_from_a_flat_footed_stance_are_feasible() {
    let id = "under_table_pick_place/default/box_from_under_table";
    let src = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\nwalk(plan, 3)\nreturn plan\n";
    let (plan, r) = run_source(id, "walk(plan, 3)", src);
    feasible_outcome(id, &plan, r);
}

/// The box set on the table, a palm-assisted climb onto the table, the step onto the box
/// without the hands, then the two-palm grasp of the banana and its lift off the shelf.
#[test]
fn banana_reference_plan_is_feasible() {
    let id = "banana/default/grasp_banana";
    let r = feasible(id, "banana.py");
    let t = task(id);
    let b = object(&t, "box");
    let table = object(&t, "table");
    // The box ends on the table top (0.725 + half height + 5 mm), the robot standing on it.
    let last = r.knots.last().expect("knots");
    let (_, p) = last
        .objects
        .iter()
        .find(|(n, _)| n == "box")
        .expect("box pose");
    let rest = table.top_z() + b.shape.half_extents()[2] + scenes::scene::REST_GAP;
    assert!((p[2] - rest).abs() < 1e-3, "box at {p:?}");
}

/// Intent: from the table top, without the box to stand on, the banana is out of reach.
/// Without balance that holds on clarabel's path only: the structured interior point's QPs
/// find the grasp with the pelvis over the table's far edge (scenes/data/banana.toml). With
/// the CoM over the soles, as holding the grasp needs, neither QP solver finds one.
#[test]
fn banana_from_the_table_top_fails_at_the_grasp() {
    let id = "banana/default/grasp_banana";
    let r = fails_at(id, "banana_from_table.py", 13);
    let channel = r.cause.and_then(|c| c.channel);
    assert!(
        matches!(channel.as_deref(), Some("left_ee" | "right_ee")),
        "{channel:?}"
    );
    let t = task(id);
    let plan = plan_of(&t, &fixture("banana_from_table.py"));
    let model = robots::g1::model();
    let balanced = solver::ik::Weights {
        balance: Some(0.0),
        ..Default::default()
    };
    for structured in [false, true] {
        let settings = Settings {
            structured,
            ..Settings::default()
        };
        let r = solver::ik::check_with(&t.scene, &model, &plan, &settings, &balanced);
        assert_eq!(
            (r.feasible, r.failed_mode),
            (false, Some(13)),
            "balanced, structured {structured}: {}",
            r.feedback
        );
    }
}

#[test]
fn parkour_pick_place_2_reference_plan_is_feasible() {
    feasible(
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
    );
}

/// Intent: table_tall cannot be served from the floor.
#[test]
fn parkour_pick_place_2_from_the_floor_fails_at_the_place() {
    let r = fails_at(
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2_from_floor.py",
        9,
    );
    assert_eq!(
        r.cause.and_then(|c| c.channel).as_deref(),
        Some("white_box")
    );
}

#[test]
fn parkour_pick_place_1_reference_plan_is_feasible() {
    feasible(
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1.py",
    );
}

/// Intent: the platform is out of reach from the floor.
#[test]
fn parkour_pick_place_1_from_the_floor_fails_at_the_place() {
    let r = fails_at(
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1_from_floor.py",
        9,
    );
    assert_eq!(r.cause.and_then(|c| c.channel).as_deref(), Some("box"));
}

/// Crouch under the table, pull the box out, stand and set it on top.
#[test]
fn under_table_reference_plan_is_feasible() {
    let id = "under_table_pick_place/default/box_from_under_table";
    let r = feasible(id, "under_table_pick_place.py");
    let t = task(id);
    let top = object(&t, "table_top");
    let b = object(&t, "box");
    let (th, bh) = (top.shape.half_extents(), b.shape.half_extents());
    let clear_of_top = |p: &[f64; 4]| {
        (p[0] - top.xyz[0]).abs() >= th[0] + bh[0] - 0.03
            || (p[1] - top.xyz[1]).abs() >= th[1] + bh[1] - 0.03
    };
    let boxes: Vec<[f64; 4]> = r.knots.iter().map(|k| k.objects[0].1).collect();
    // Out from under the table top (within the 3 cm corner cut the sweep allows) at some knot
    // before it ends on top of it: top 0.65 + half height + 5 mm.
    assert!(
        boxes.iter().any(clear_of_top),
        "the box never leaves the table's footprint: {boxes:?}"
    );
    let last = boxes.last().expect("knots");
    let rest = top.xyz[2] + th[2] + bh[2] + scenes::scene::REST_GAP;
    assert!((last[2] - rest).abs() < 1e-3, "{last:?}");
}

/// Intent: the box must come out from under the table before it can go on top. The crouched
/// grasp (mode 9) is feasible; setting the box on the table top from under it (mode 11) is
/// not. Probing prefixes from the solution of the walk alone, which stands still because
/// nothing after it is in view, once put the failure at the grasp instead.
#[test]
fn under_table_without_pulling_the_box_out_fails_at_the_place() {
    let r = fails_at(
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place_no_pull_out.py",
        11,
    );
    assert_eq!(r.cause.and_then(|c| c.channel).as_deref(), Some("box"));
}

/// Both boxes lifted out of the corridor onto the wall tops, then out to the exit.
#[test]
fn move_through_clutter_reference_plan_is_feasible() {
    let id = "move_through_clutter/default/reach_exit";
    let r = feasible(id, "move_through_clutter.py");
    let t = task(id);
    let wall = object(&t, "wall_left");
    let inner = wall.xyz[1] - wall.shape.half_extents()[1];
    let last = r.knots.last().expect("knots");
    for (name, p) in &last.objects {
        let o = t
            .scene
            .objects
            .iter()
            .find(|o| &o.name == name)
            .expect("object");
        let h = o.shape.half_extents();
        // On a wall top (0.70 + half height + 5 mm) and wholly outside the corridor.
        let rest = wall.top_z() + h[2] + scenes::scene::REST_GAP;
        assert!((p[2] - rest).abs() < 1e-3, "{name} at {p:?}");
        assert!(
            p[1].abs() - h[0].max(h[1]) >= inner - 1e-3,
            "{name} at {p:?}"
        );
    }
}

/// Intent: the boxes block the corridor; walking on without moving them does not reach the
/// exit.
#[test]
fn move_through_clutter_without_moving_the_boxes_fails_at_the_exit() {
    let r = fails_at(
        "move_through_clutter/default/reach_exit",
        "move_through_clutter_boxes_left.py",
        22,
    );
    assert_eq!(
        r.cause.and_then(|c| c.channel).as_deref(),
        Some("right_sole")
    );
}

#[test]
fn climb_table_box_reference_plan_is_feasible() {
    let r = feasible(
        "climb_table_box/default/on_table_with_box",
        "climb_table_box.py",
    );
    // The box, carried up the step, is set down on the table top (0.70 + 0.125 + 5 mm)
    // beside the soles that landed there in modes 10 and 12.
    let last = r.knots.last().expect("knots");
    assert!(
        (last.objects[0].1[2] - 0.83).abs() < 1e-3,
        "{:?}",
        last.objects[0]
    );
}

#[test]
fn long_distance_reference_plan_is_feasible() {
    let r = feasible(
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place.py",
    );
    let last = r.knots.last().expect("knots");
    assert!(
        last.objects[0].1[0] > 2.6,
        "the box ends on the far table: {:?}",
        last.objects[0]
    );
}

/// Intent: about 3 m of walking with the box; one step does not get there.
#[test]
fn long_distance_with_a_short_walk_fails_at_the_place() {
    let r = fails_at(
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place_short_walk.py",
        9,
    );
    assert_eq!(r.cause.and_then(|c| c.channel).as_deref(), Some("box"));
}

#[test]
fn box_stacking_reference_plan_is_feasible() {
    let r = feasible("box_stacking/default/stack_three", "box_stacking.py");
    let last = r.knots.last().expect("knots");
    let z = |name: &str| {
        last.objects
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p[2])
            .expect("object")
    };
    // Three boxes high: 0.13, then 0.25 + 5 mm per level.
    assert!(
        (z("box_b") - 0.385).abs() < 1e-3 && (z("box_c") - 0.64).abs() < 1e-3,
        "{:?}",
        last.objects
    );
}

/// How far the CoM of `q` lies inside the ground projection of the supports that `values`
/// (one knot's contact values) name: sole corners, and palms on top faces. Negative outside.
/// Brute force over point pairs, so that it shares nothing with the solver's hull.
fn com_margin(
    scene: &scenes::Scene,
    model: &robots::Model,
    q: &[f64],
    values: &[scenes::ContactValue],
) -> Option<f64> {
    let mut data = robots::Data::new(model);
    robots::forward_kinematics(model, &mut data, q);
    let mut pts: Vec<Vec3> = Vec::new();
    for (c, ch) in scene.channels.iter().enumerate() {
        let Some(f) = values[c].env_id().and_then(|e| scene.feature(e)) else {
            continue;
        };
        let Some(frame) = model.contacts.iter().find(|f| f.channel == ch.name) else {
            continue;
        };
        let body = &data.body_pose[frame.body];
        match ch.kind {
            ChannelKind::Sole => pts.extend(frame.corners(body)),
            ChannelKind::Ee if f.face == scenes::geometry::Face::Top => {
                pts.push(frame.world_pose(body).trans)
            }
            _ => {}
        }
    }
    let com = robots::center_of_mass(model, &data, &mut robots::CenterOfMass::new(model));
    let cross = |o: Vec3, a: Vec3, b: Vec3| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut margin: Option<f64> = None;
    for &a in &pts {
        for &b in &pts {
            let l = ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt();
            // A hull edge, counter-clockwise: every point on its left.
            if l < 1e-6 || pts.iter().any(|&p| cross(a, b, p) < -1e-9) {
                continue;
            }
            let d = cross(a, b, com) / l;
            margin = Some(margin.map_or(d, |m: f64| m.min(d)));
        }
    }
    margin
}

#[test]
fn the_balanced_start_keeps_the_com_over_the_support_where_the_check_does_not() {
    let id = "parkour_pick_place_1/default/box_on_platform";
    let t = task(id);
    let (plan, plain) = run(id, "parkour_pick_place_1.py");
    assert!(plain.feasible, "{}", plain.feedback);
    let model = robots::g1::model();
    let margin = 0.02;
    let b = solver::ik::balanced(&t.scene, &model, &plan, &Settings::default(), margin)
        .expect("the step-up is feasible with the CoM over its supports");
    let layout = solver::ik::plan::layout(&plan.modes);
    let worst = |r: &Report| {
        r.knots
            .iter()
            .enumerate()
            .filter_map(|(k, kn)| {
                com_margin(&t.scene, &model, &kn.q, &layout.knots[k].values).map(|m| (m, k))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("knots with supports")
    };
    let (wb, kb) = worst(&b);
    eprintln!("balanced: CoM at least {wb:.4} m inside (knot {kb})");
    assert!(wb > margin - 3e-3, "knot {kb}: the CoM is {wb:.4} m inside");
    // The check alone leaves balance to the TO: its CoM leaves the support (by 0.33 m at
    // one knot of this plan).
    let (wp, kp) = worst(&plain);
    eprintln!("check: CoM at least {wp:.4} m inside (knot {kp})");
    assert!(
        wp < 0.0,
        "knot {kp}: the check's CoM is {wp:.4} m inside already"
    );
    // And the balanced knots keep every contact, limit and clearance the check does.
    verify(id, &plan, &b);
}

/// The reference plans (kinematically feasible on their default scenes), by task.
const REFERENCE: [(&str, &str); 8] = [
    ("banana/default/grasp_banana", "banana.py"),
    ("box_stacking/default/stack_three", "box_stacking.py"),
    (
        "climb_table_box/default/on_table_with_box",
        "climb_table_box.py",
    ),
    (
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place.py",
    ),
    (
        "move_through_clutter/default/reach_exit",
        "move_through_clutter.py",
    ),
    (
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1.py",
    ),
    (
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
    ),
    (
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place.py",
    ),
];

/// The plans that skip their scene's intent and fail the check, by task.
const FAILING: [(&str, &str); 6] = [
    ("banana/default/grasp_banana", "banana_from_table.py"),
    (
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2_from_floor.py",
    ),
    (
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1_from_floor.py",
    ),
    (
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place_short_walk.py",
    ),
    (
        "move_through_clutter/default/reach_exit",
        "move_through_clutter_boxes_left.py",
    ),
    (
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place_no_pull_out.py",
    ),
];

/// Variations the reference plans are tried on beside `default`: the mirror and the first
/// five seeded draws (the search's first variations).
const VARIATIONS: [&str; 6] = ["mirror", "v1", "v2", "v3", "v4", "v5"];

/// `id` with its variation replaced by `variation`.
fn on_variation(id: &str, variation: &str) -> String {
    let mut parts: Vec<&str> = id.split('/').collect();
    parts[1] = variation;
    parts.join("/")
}

/// `src` with the step count of its last `walk(plan, N)` moved by `delta`; `None` when it has
/// no walk or the count would drop below one.
fn walk_steps_moved(src: &str, delta: i64) -> Option<String> {
    let at = src.rfind("walk(plan, ")? + "walk(plan, ".len();
    let len = src[at..].find(')')?;
    let n: i64 = src[at..at + len].trim().parse().ok()?;
    let m = n + delta;
    (m >= 1).then(|| format!("{}{m}{}", &src[..at], &src[at + len..]))
}

/// The prefix property of the verdict: when the check names mode k, the check of modes
/// 0..k-1 alone is feasible and that of modes 0..k fails at k. Returns k.
fn failing_mode_is_the_first_infeasible_prefix(id: &str, plan: &ContactPlan, r: &Report) -> usize {
    let t = task(id);
    let model = robots::g1::model();
    let k = r.failed_mode.expect("a failing mode");
    if k > 0 {
        let before = solver::ik::check_upto(&t.scene, &model, plan, k - 1, &Settings::default());
        assert!(
            before.feasible,
            "{id}: the check names mode {k}, but modes 0..{} alone fail: {}",
            k - 1,
            before.feedback
        );
    }
    let at = solver::ik::check_upto(&t.scene, &model, plan, k, &Settings::default());
    assert_eq!(
        (at.feasible, at.failed_mode),
        (false, Some(k)),
        "{id}: the check names mode {k}, but modes 0..{k} alone: {}",
        at.feedback
    );
    eprintln!(
        "{id}: modes 0..{k} fail at mode {k}, modes 0..{} pass",
        k.max(1) - 1
    );
    k
}

/// Over every failing fixture and every reference plan the check fails on a variation, the
/// failing mode named is the first whose prefix fails: the feedback sends a repair to the
/// mode that blocks the plan, not to an earlier one the local solver missed from one start.
#[test]
#[ignore = "slow: 18 failing plans, each checked whole and on two prefixes: 19 min in the test build"]
fn the_failing_mode_is_the_first_infeasible_prefix() {
    let mut cases: Vec<(String, String)> = FAILING
        .iter()
        .map(|(id, f)| (id.to_string(), fixture(f)))
        .collect();
    for (id, f) in REFERENCE {
        for v in VARIATIONS {
            cases.push((on_variation(id, v), fixture(f)));
        }
    }
    let mut failing = 0;
    for (id, src) in &cases {
        let (plan, r) = run_source(id, "", src);
        if r.feasible {
            continue;
        }
        failing += 1;
        failing_mode_is_the_first_infeasible_prefix(id, &plan, &r);
    }
    // Every failing fixture is among them.
    assert!(failing >= FAILING.len(), "{failing} failing plans");
}

/// The false-negative rate of the check on plans some start shows feasible: the reference
/// plans on the default scene, the mirror and v1..v5, and on the default scene with one step
/// more and one less in their last walk, where the variation's start can be held
/// (`check_upto` 0). A plan counts as feasible when the check or the whole-plan check
/// ([`solver::ik::check_whole_plan`]: no sequential pass, the solve from the plain guess
/// first, other starts throughout) finds it so; a false negative is one the check fails.
/// The check's whole-plan verdict is the bisection check's ([`solver::ik::check_by_bisection`])
/// by construction, so one rate serves both. Prints the rates; the check's must stay at or
/// under 5 % (issue 49).
#[test]
#[ignore = "slow: 70 variants, each checked twice: 22 min in the test build"]
fn false_negatives_on_feasible_variants() {
    let model = robots::g1::model();
    let (mut feasible, mut failing, mut fn_new, mut fn_other, mut skipped) = (0, 0, 0, 0, 0);
    for (id, f) in REFERENCE {
        let src = fixture(f);
        for v in std::iter::once("default").chain(VARIATIONS) {
            let vid = on_variation(id, v);
            let t = task(&vid);
            // The step counts moved on the default scene only: the variations' jitter already
            // moves where the walks must go.
            let moved = |d: i64| walk_steps_moved(&src, d).filter(|_| v == "default");
            let variants = [
                ("as written", Some(src.clone())),
                ("one step more", moved(1)),
                ("one step less", moved(-1)),
            ];
            for (what, s) in variants {
                let Some(s) = s else { continue };
                let Ok((plan, _)) = evaluate(&t.scene, &s, &Limits::default()) else {
                    continue;
                };
                if !scenes::rules::check(&t.scene, &plan).is_empty() {
                    continue;
                }
                let start =
                    solver::ik::check_upto(&t.scene, &model, &plan, 0, &Settings::default());
                if !start.feasible {
                    skipped += 1;
                    eprintln!("{vid} {what}: start not held ({})", start.feedback);
                    continue;
                }
                let new = check(&t.scene, &model, &plan, &Settings::default());
                let other =
                    solver::ik::check_whole_plan(&t.scene, &model, &plan, &Settings::default());
                eprintln!(
                    "{vid} {what}: check {} ({:?}, {:.2} s), whole-plan check {} ({:?}, {:.2} s)",
                    new.feasible,
                    new.failed_mode,
                    new.solve_time,
                    other.feasible,
                    other.failed_mode,
                    other.solve_time
                );
                if new.feasible || other.feasible {
                    feasible += 1;
                    fn_new += usize::from(!new.feasible);
                    fn_other += usize::from(!other.feasible);
                } else {
                    failing += 1;
                }
            }
        }
    }
    let rate = |n: usize| 100.0 * n as f64 / feasible.max(1) as f64;
    eprintln!(
        "{feasible} feasible variants, {failing} failed by both ({skipped} skipped: start not held); false negatives: check {fn_new} ({:.1} %), whole-plan check {fn_other} ({:.1} %)",
        rate(fn_new),
        rate(fn_other)
    );
    assert!(feasible > 0);
    assert!(rate(fn_new) <= 5.0, "false negatives {:.1} %", rate(fn_new));
}
