//! The warm start: nominal posture, the base placed where each mode's contacts imply, walks
//! interpolated toward the next non-walk mode, carried objects in front of the pelvis.

use robots::spatial::Vec3;
use scenes::scene::{ChannelKind, LEFT_EE, LEFT_SOLE, RIGHT_EE, RIGHT_SOLE};
use scenes::{ContactPlan, ContactValue, ModeSource};

use super::plan::KnotKind;
use super::problem::{Problem, REST_GAP, State, face_coords, object_pose};

/// Horizontal distance from the pelvis to a grasp target, m.
const REACH: f64 = 0.36;
/// Horizontal clearance kept between the pelvis and furniture in the guess, m.
const PELVIS_CLEAR: f64 = 0.12;
/// A carried object's centre ahead of the pelvis, m.
const CARRY: f64 = 0.38;
/// The pelvis in front of a raised surface's edge before a step up onto it, m.
const STEP_BACK: f64 = 0.25;

#[derive(Clone, Copy, Debug)]
struct Base {
    x: f64,
    y: f64,
    z: f64,
    yaw: f64,
    /// Height of the soles' support, so that `z - floor` is the pelvis height above them.
    floor: f64,
}

fn clamp_into(p: Vec3, center: Vec3, u: Vec3, v: Vec3, half: [f64; 2], inset: f64) -> Vec3 {
    let rel = p - center;
    let a = rel
        .dot(&u)
        .clamp(-(half[0] - inset).max(0.0), (half[0] - inset).max(0.0));
    let b = rel
        .dot(&v)
        .clamp(-(half[1] - inset).max(0.0), (half[1] - inset).max(0.0));
    center + u * a + v * b
}

/// Where the hands reach for (the mean of the faces they touch) in the first mode, after
/// mode `k`, that follows a sole standing on object `o`; `None` when no sole stands on it.
fn reach_from_atop(p: &Problem, plan: &ContactPlan, k: usize, o: usize) -> Option<Vec3> {
    let scene = p.scene;
    let on_o = |v: ContactValue| {
        v.env_id()
            .and_then(|e| scene.feature(e))
            .is_some_and(|f| f.object == o)
    };
    let lifted = |m: usize| {
        scene
            .object_channel(o)
            .is_some_and(|c| plan.modes[m].values[c].is_free())
    };
    // The first mode a sole stands on it, unless it is picked up again before that (then
    // this placement is not the one stood on).
    let atop = (k + 1..plan.modes.len())
        .take_while(|&m| !lifted(m))
        .find(|&m| {
            [LEFT_SOLE, RIGHT_SOLE]
                .iter()
                .any(|&c| on_o(plan.modes[m].values[c]))
        })?;
    plan.modes[atop..].iter().find_map(|m| {
        let faces: Vec<Vec3> = [LEFT_EE, RIGHT_EE]
            .iter()
            .filter_map(|&c| match m.values[c] {
                ContactValue::Env { env_id } if !on_o(m.values[c]) => scene
                    .feature(env_id)
                    .map(|f| Vec3::from(scene.objects[f.object].rect(f.face).center)),
                _ => None,
            })
            .collect();
        (!faces.is_empty()).then(|| faces.iter().sum::<Vec3>() / faces.len() as f64)
    })
}

/// A warm-start state for `p`, whose modes are the first ones of `plan`.
pub fn warm_start(p: &Problem, plan: &ContactPlan) -> State {
    warm_start_with(p, plan, false)
}

/// [`warm_start`], with `ahead` the walks head for the next mode that places the base: a
/// mode that steps onto nothing new and reaches for no fixed or resting face (the hands on a
/// carried box) is interpolated like a walk, a mode that sets a carried object down on a
/// raised fixed support stands [`CARRY`] back from where it lands, facing it, and the mode
/// before a step up onto a raised surface stands [`STEP_BACK`] in front of its edge. The sequential pass, which follows the guess knot by knot, takes it; the whole-plan
/// solve keeps the guess without it, on which its verdicts were measured.
pub fn warm_start_with(p: &Problem, plan: &ContactPlan, ahead: bool) -> State {
    let scene = p.scene;
    let model = p.model;
    // Bases over the whole plan, not only the prefix being solved: a prefix that ends in a
    // walk heads where the plan goes next, so that its solution is a start worth extending.
    let nmodes = plan.modes.len();
    let start = Base {
        x: scene.robot.base_xyz[0],
        y: scene.robot.base_xyz[1],
        z: scene.robot.base_xyz[2],
        yaw: scene.robot.base_yaw,
        floor: scene.objects[scene.robot.support].top_z(),
    };
    let floor_top = start.floor;
    // Pelvis height above the soles in the model's nominal posture (0.757 m for the G1).
    let stand = robots::config::nominal(model)[2];
    // Object positions as the modes go, and the base each mode implies.
    let mut obj: Vec<[f64; 4]> = p
        .movables
        .iter()
        .map(|&o| {
            let x = scene.objects[o].xyz;
            [x[0], x[1], x[2], 0.0]
        })
        .collect();
    let mut bases: Vec<Option<Base>> = vec![None; nmodes];
    let mut objs_by_mode: Vec<Vec<[f64; 4]>> = Vec::with_capacity(nmodes);
    let mut prev = start;
    // Whether the mode before placed the base ([`warm_start_with`]'s `ahead`).
    let mut prev_informative: Option<bool> = None;
    for k in 0..nmodes {
        let values = &plan.modes[k].values;
        let mut b = prev;
        // Soles: the pelvis over the highest support, inside any new raised surface, and over
        // a level surface the soles move onto when it is not there yet (an exit beyond the
        // floor's end).
        let mut top = f64::NEG_INFINITY;
        let mut raised: Option<Vec3> = None;
        // With `ahead`: the pelvis in front of the raised face's edge, for the mode before.
        let mut approach: Option<Vec3> = None;
        let mut informative = k == 0;
        for c in [LEFT_SOLE, RIGHT_SOLE] {
            if let ContactValue::Env { env_id } = values[c]
                && let Some(f) = scene.feature(env_id)
            {
                let o = &scene.objects[f.object];
                // A movable object stands where the plan has put it by now.
                let moved = p.slot_of[f.object].map_or(Vec3::zeros(), |ss| {
                    Vec3::new(obj[ss][0], obj[ss][1], obj[ss][2]) - Vec3::from(o.xyz)
                });
                let t = o.top_z() + moved.z;
                top = top.max(t);
                let r = o.rect(f.face);
                let into = |inset: f64| {
                    clamp_into(
                        Vec3::new(prev.x, prev.y, t),
                        Vec3::from(r.center) + moved,
                        Vec3::from(r.u),
                        Vec3::from(r.v),
                        r.half,
                        inset,
                    )
                };
                let off_face = (into(0.0) - Vec3::new(prev.x, prev.y, t)).norm() > 1e-6;
                if t > floor_top + 0.05 || off_face {
                    raised = Some(into(0.15));
                    approach = Some(into(-STEP_BACK));
                }
            }
        }
        if top.is_finite() {
            b.z = top + stand;
            b.floor = top;
        }
        if let Some(at) = raised {
            b.x = at.x;
            b.y = at.y;
            informative = true;
            // The mode before stands in front of the edge, unless it placed the base itself.
            if let (true, Some(front), Some(before)) = (ahead, approach, k.checked_sub(1))
                && bases[before].is_none()
                && prev_informative.is_some_and(|i| !i)
            {
                let mut f = prev;
                f.x = front.x;
                f.y = front.y;
                bases[before] = Some(f);
            }
        }
        // Hands: stand back from the mean target, facing it.
        let mut targets = Vec::new();
        // With `ahead`, a carried object's faces place nothing: it goes where the base goes.
        let carried = |face: &super::problem::FaceRef| {
            ahead
                && scene
                    .object_channel(face.object)
                    .is_some_and(|oc| values[oc].is_free())
        };
        for c in [LEFT_EE, RIGHT_EE] {
            if let ContactValue::Env { env_id } = values[c]
                && let Some(face) = p.face(env_id)
                && !carried(&face)
            {
                let holder = face
                    .slot
                    .map_or(robots::spatial::Se3::IDENTITY, |s| object_pose(&obj[s]));
                targets.push(holder.act_point(&face.center));
            }
        }
        let holding = !targets.is_empty();
        if holding && raised.is_none() {
            informative = true;
            let t = targets.iter().fold(Vec3::zeros(), |a, x| a + x) / targets.len() as f64;
            let (dx, dy) = (t.x - prev.x, t.y - prev.y);
            let dist = (dx * dx + dy * dy).sqrt();
            let yaw = if dist > 0.05 { dy.atan2(dx) } else { prev.yaw };
            b.yaw = yaw;
            b.x = t.x - REACH * yaw.cos();
            b.y = t.y - REACH * yaw.sin();
            // Low targets: crouch (the pelvis about 0.35 m above them, not below 0.45 m over the
            // soles).
            b.z = b.z.min((t.z + 0.35).max(top.max(floor_top) + 0.45));
            // Not inside furniture: back off along the approach until the pelvis clears every
            // fixed box that reaches the body's height band.
            for _ in 0..40 {
                let inside = scene.objects.iter().enumerate().any(|(i, o)| {
                    let h = o.shape.half_extents();
                    !o.is_movable()
                        && h[2] > 0.0
                        && i != scene.robot.support
                        && (b.x - o.xyz[0]).abs() < h[0] + PELVIS_CLEAR
                        && (b.y - o.xyz[1]).abs() < h[1] + PELVIS_CLEAR
                        && o.xyz[2] + h[2] > b.z - 0.5
                        && o.xyz[2] - h[2] < b.z + 0.6
                });
                if !inside {
                    break;
                }
                b.x -= 0.05 * yaw.cos();
                b.y -= 0.05 * yaw.sin();
            }
        }
        let walk = matches!(plan.sources.get(k), Some(ModeSource::Walk { .. }));
        // Walking with an object in the hands: back off until it clears the footprint of every
        // fixed box that overhangs the floor (a table top), so that a box pulled from under a
        // table is guessed out in front of it, not still under it, when it is set on top.
        if walk {
            let held = |s: usize| {
                let o = p.movables[s];
                scene.object_channel(o).is_some_and(|c| values[c].is_free())
            };
            let carried: Vec<usize> = (0..p.movables.len()).filter(|&s| held(s)).collect();
            for _ in 0..40 {
                let (x, y) = (b.x + CARRY * b.yaw.cos(), b.y + CARRY * b.yaw.sin());
                let blocked = carried.iter().any(|&s| {
                    let h = scene.objects[p.movables[s]].shape.half_extents();
                    let r = h[0].max(h[1]) + 0.05;
                    scene.objects.iter().enumerate().any(|(i, o)| {
                        let oh = o.shape.half_extents();
                        !o.is_movable()
                            && oh[2] > 0.0
                            && i != scene.robot.support
                            && o.xyz[2] - oh[2] > b.floor + 0.05
                            && (x - o.xyz[0]).abs() < oh[0] + r
                            && (y - o.xyz[1]).abs() < oh[1] + r
                    })
                });
                if !blocked {
                    break;
                }
                b.x -= 0.05 * b.yaw.cos();
                b.y -= 0.05 * b.yaw.sin();
                bases[k] = Some(b);
            }
        }
        // Objects: carried ones ride ahead of the pelvis; placed ones land on their support.
        for (s, &o) in p.movables.iter().enumerate() {
            let c = scene.object_channel(o);
            let Some(c) = c else { continue };
            match values[c] {
                ContactValue::Free => {
                    // Just picked up: 5 cm above where it rested. Then it rises and falls with
                    // the pelvis (so it is not swung through a table top it sat under).
                    let picked = k > 0 && !plan.modes[k - 1].values[c].is_free();
                    let z = if picked {
                        obj[s][2] + 0.05
                    } else {
                        obj[s][2] + (b.z - prev.z)
                    };
                    obj[s] = [
                        b.x + CARRY * b.yaw.cos(),
                        b.y + CARRY * b.yaw.sin(),
                        z,
                        b.yaw,
                    ];
                }
                ContactValue::Object { env_id, .. }
                    if k > 0 && plan.modes[k - 1].values[c] != values[c] =>
                {
                    if let Some(f) = scene.feature(env_id) {
                        let r = scene.objects[f.object].rect(f.face);
                        let h = scene.objects[o].shape.half_extents();
                        let support_pose = match p.slot_of[f.object] {
                            Some(ss) => {
                                Vec3::new(obj[ss][0], obj[ss][1], obj[ss][2])
                                    - Vec3::from(scene.objects[f.object].xyz)
                            }
                            None => Vec3::zeros(),
                        };
                        let center = Vec3::from(r.center) + support_pose;
                        // Set down where it serves: as near as the face allows to what the
                        // hands reach for once the robot stands on it, if it ever does.
                        let aim = reach_from_atop(p, plan, k, o)
                            .unwrap_or(Vec3::new(obj[s][0], obj[s][1], 0.0));
                        let at = clamp_into(
                            Vec3::new(aim.x, aim.y, 0.0),
                            center,
                            Vec3::from(r.u),
                            Vec3::from(r.v),
                            r.half,
                            h[0].max(h[1]),
                        );
                        obj[s] = [at.x, at.y, center.z + h[2] + REST_GAP, 0.0];
                        let carried = plan.modes[k - 1].values[c].is_free();
                        let raised_support = center.z > floor_top + 0.05;
                        if ahead && carried && p.slot_of[f.object].is_none() && raised_support {
                            let (dx, dy) = (at.x - prev.x, at.y - prev.y);
                            if dx.hypot(dy) > CARRY {
                                b.yaw = dy.atan2(dx);
                                b.x = at.x - CARRY * b.yaw.cos();
                                b.y = at.y - CARRY * b.yaw.sin();
                            }
                            informative = true;
                        }
                    }
                }
                _ => {}
            }
        }
        // With `ahead`, a mode that placed nothing is interpolated between those that did.
        if !walk && (informative || !ahead) {
            bases[k] = Some(b);
        }
        prev_informative = Some(informative && !walk);
        objs_by_mode.push(obj.clone());
        prev = b;
    }
    // Walk modes: interpolate between the bases before and after.
    let known: Vec<usize> = (0..nmodes).filter(|&k| bases[k].is_some()).collect();
    let mut filled = vec![start; nmodes];
    for k in 0..nmodes {
        filled[k] = match bases[k] {
            Some(b) => b,
            None => {
                let before = known.iter().rev().find(|&&j| j < k).copied();
                let after = known.iter().find(|&&j| j > k).copied();
                match (before, after) {
                    (Some(a), Some(c)) => {
                        let t = (k - a) as f64 / (c - a) as f64;
                        let (ba, bc) = (bases[a].unwrap_or(start), bases[c].unwrap_or(start));
                        Base {
                            x: ba.x + t * (bc.x - ba.x),
                            y: ba.y + t * (bc.y - ba.y),
                            z: ba.z + t * (bc.z - ba.z),
                            yaw: ba.yaw + t * (bc.yaw - ba.yaw),
                            floor: ba.floor + t * (bc.floor - ba.floor),
                        }
                    }
                    (Some(a), None) => bases[a].unwrap_or(start),
                    (None, Some(c)) => bases[c].unwrap_or(start),
                    (None, None) => start,
                }
            }
        };
    }
    // Knots.
    let mut q = Vec::new();
    let mut objs = Vec::new();
    for knot in &p.layout.knots {
        let b = match knot.kind {
            KnotKind::Interior => filled[knot.mode],
            KnotKind::Switch => {
                let (a, c) = (filled[knot.mode - 1], filled[knot.mode]);
                Base {
                    x: 0.5 * (a.x + c.x),
                    y: 0.5 * (a.y + c.y),
                    z: 0.5 * (a.z + c.z),
                    yaw: 0.5 * (a.yaw + c.yaw),
                    floor: 0.5 * (a.floor + c.floor),
                }
            }
        };
        let mut qk = robots::config::neutral(model);
        robots::config::place_base(&mut qk, b.x, b.y, b.yaw);
        qk[2] = b.z;
        for j in 0..model.njoints() {
            qk[model.idx_q(j)] = model.nominal[j];
        }
        q.push(qk);
        let m = match knot.kind {
            KnotKind::Interior => knot.mode,
            KnotKind::Switch => knot.mode - 1,
        };
        objs.push(objs_by_mode[m].clone());
    }
    let mut state = State {
        q,
        obj: objs,
        phase: Vec::new(),
    };
    state.phase = initial_phases(p, &state);
    state
}

/// A start for `p` from the solution `prev` of a shorter prefix. Its knots are kept up to the
/// end of its last mode that is not a walk: a trailing walk was solved with nothing ahead of
/// it and stood still. The knots after that come from the whole-plan guess, moved so that it
/// continues from the last kept knot; the objects stay where that knot has them.
/// Phases whose first knot is kept are kept, the others are read off the knots.
pub fn extend(p: &Problem, prev: &State, plan: &ContactPlan) -> State {
    let nk = p.vars.knots;
    let walk = |m: usize| matches!(plan.sources.get(m), Some(ModeSource::Walk { .. }));
    let mut keep = prev.q.len().min(nk);
    while keep > 1 && walk(p.layout.knots[keep - 1].mode) {
        keep -= 1;
    }
    let guess = warm_start(p, plan);
    let Some(anchor) = keep.checked_sub(1) else {
        return guess;
    };
    let mut q = prev.q[..keep].to_vec();
    let mut obj = prev.obj[..keep].to_vec();
    let (dx, dy) = (
        prev.q[anchor][0] - guess.q[anchor][0],
        prev.q[anchor][1] - guess.q[anchor][1],
    );
    for k in keep..nk {
        let mut qk = guess.q[k].clone();
        qk[0] += dx;
        qk[1] += dy;
        q.push(qk);
        // Objects stay where the last kept knot has them: a contact the new modes cannot make
        // then shows up on that contact, which the feedback names.
        obj.push(prev.obj[anchor].clone());
    }
    let mut state = State {
        q,
        obj,
        phase: Vec::new(),
    };
    let fresh = initial_phases(p, &state);
    state.phase = fresh
        .into_iter()
        .enumerate()
        .map(|(i, f)| {
            let kept = p.phases()[i].knots[0] < keep;
            prev.phase
                .get(i)
                .filter(|x| kept && x.len() == f.len())
                .cloned()
                .unwrap_or(f)
        })
        .collect();
    state
}

/// Phase variables read off the knots: each contact where its first knot puts it, projected
/// onto the face.
fn initial_phases(p: &Problem, state: &State) -> Vec<Vec<f64>> {
    let mut data = robots::Data::new(p.model);
    let mut out = Vec::new();
    for ph in p.phases() {
        let k = ph.knots[0];
        let Some(env_id) = ph.value.env_id() else {
            out.push(vec![0.0; 3]);
            continue;
        };
        let Some(face) = p.face(env_id) else {
            out.push(vec![0.0; 3]);
            continue;
        };
        let holder = p.holder_pose(state, k, &face);
        let inv = holder.inverse();
        match p.scene.channels[ph.channel].kind {
            ChannelKind::Sole | ChannelKind::Ee => {
                robots::forward_kinematics(p.model, &mut data, &state.q[k]);
                let (point, heading) = match p.contact_frame(ph.channel) {
                    Some(f) => {
                        let pose = f.world_pose(&data.body_pose[f.body]);
                        (pose.trans, pose.rot.column(0).into_owned())
                    }
                    None => (holder.trans, Vec3::x()),
                };
                let (local, yaw) = face_coords(&face, &inv, &point, &heading);
                let on = clamp_into(local, face.center, face.u, face.v, face.half, 0.1);
                let mut x = vec![on.x, on.y, on.z];
                if p.scene.channels[ph.channel].kind == ChannelKind::Sole {
                    x.push(yaw);
                }
                out.push(x);
            }
            ChannelKind::Object(o) => {
                let s = p.slot_of[o].unwrap_or(0);
                let pos = Vec3::new(state.obj[k][s][0], state.obj[k][s][1], state.obj[k][s][2]);
                let rel = inv.act_point(&pos) - face.center;
                let holder_yaw = face.slot.map_or(0.0, |hs| state.obj[k][hs][3]);
                out.push(vec![
                    rel.dot(&face.u),
                    rel.dot(&face.v),
                    state.obj[k][s][3] - holder_yaw,
                ]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::plan::layout;
    use crate::ik::problem::Weights;
    use scenes::program::{Limits, evaluate};

    /// The banana task.
    fn banana() -> scenes::Task {
        let lib = scenes::SceneLibrary::builtin().expect("scenes");
        lib.task(&scenes::TaskId::parse("banana/default/grasp_banana").expect("id"))
            .expect("task")
    }

    /// Runs `f` on the warm start of `src` for `task`.
    fn guessed(task: &scenes::Task, src: &str, f: impl FnOnce(&Problem, &ContactPlan, &State)) {
        let (plan, _) = evaluate(&task.scene, src, &Limits::default()).expect("runs");
        let model = robots::g1::model();
        let p = Problem::new(&task.scene, &model, layout(&plan.modes), Weights::default());
        let state = warm_start(&p, &plan);
        f(&p, &plan, &state);
    }

    /// The start of every banana plan: two steps to the box, grasp, lift, three steps to the
    /// table, set it on the table top, release.
    const BANANA_BOX_ON_TABLE: &str =
        "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
walk(plan, 2)
append_mode(plan, left_ee=(21, 1), right_ee=(23, 1))
append_mode(plan, box=())
walk(plan, 3)
append_mode(plan, box=(6, 2, 1))
append_mode(plan, left_ee=(), right_ee=())
";

    /// The pelvis x of each knot's guess for the reference fixture `file` of `task`, without
    /// and with `ahead`, and the layout's knots.
    fn pelvis_x(task: &str, file: &str) -> (Vec<f64>, Vec<f64>, Vec<crate::ik::plan::Knot>) {
        let mut out = None;
        crate::ik::fixtures::on_problem(task, file, |p, plan| {
            let x = |ahead| {
                let s = warm_start_with(p, plan, ahead);
                s.q.iter().map(|q| q[0]).collect::<Vec<f64>>()
            };
            out = Some((x(false), x(true), p.layout.knots.clone()));
        });
        out.expect("ran")
    }

    /// The climb's walk to the table: with `ahead` it ends in front of the table's edge
    /// (x 0.25) for the step up; without, it stays where the box was grasped (x -0.86) and
    /// the step up's switch knot jumps halfway onto the table.
    #[test]
    fn ahead_the_walk_before_a_step_up_ends_in_front_of_the_edge() {
        let (plain, ahead, knots) = pelvis_x(
            "climb_table_box/default/on_table_with_box",
            "climb_table_box.py",
        );
        // The interior knot of the mode before the first that puts a sole on the table.
        let up = knots
            .iter()
            .position(|k| {
                k.kind == crate::ik::plan::KnotKind::Switch && k.values[1].env_id() == Some(2)
            })
            .expect("a step onto the table top (env_id 2)");
        let before = up - 1;
        let edge = 0.7 - 0.45;
        assert!(
            (ahead[before] - (edge - STEP_BACK)).abs() < 0.02,
            "ahead: {:.3} before the step up",
            ahead[before]
        );
        assert!(plain[before] < edge - 0.5, "plain: {:.3}", plain[before]);
    }

    /// The long carry's ten steps: with `ahead` they head for the far table the box is set
    /// on (near edge x 2.6), the box landing [`CARRY`] ahead of the pelvis; without, the
    /// walk covers under half a metre.
    #[test]
    fn ahead_the_walk_heads_where_the_carried_box_is_set_down() {
        let (plain, ahead, knots) = pelvis_x(
            "long_distance_pick_place/default/box_on_far_table",
            "long_distance_pick_place.py",
        );
        let place = knots
            .iter()
            .position(|k| {
                k.values[4].env_id() == Some(8)
                    || matches!(k.values[4], ContactValue::Object { env_id: 8, .. })
            })
            .expect("the placement on the far table (env_id 8)");
        assert!(
            ahead[place] > 2.1,
            "ahead: {:.3} at the placement",
            ahead[place]
        );
        assert!(plain[place] < 0.0, "plain: {:.3}", plain[place]);
    }

    /// The box that the robot will stand on to reach the banana is guessed set down on the
    /// table as near the shelf as the table top allows, not where it was carried to.
    #[test]
    fn an_object_to_stand_on_is_set_down_toward_what_the_hands_reach_for_from_it() {
        let task = banana();
        let src = BANANA_BOX_ON_TABLE.to_string()
            + "append_mode(plan, left_ee=(20, 1), right_ee=(20, 1))
append_mode(plan, right_sole=())
append_mode(plan, right_sole=(20, 1))
append_mode(plan, left_ee=(27, 1), right_ee=(29, 1))
return plan
";
        guessed(&task, &src, |p, _, state| {
            let table = &task.scene.objects[task.scene.object_index("table").expect("table")];
            let h = task.scene.objects[p.movables[0]].shape.half_extents();
            // The table's far edge less the box's half size (the clamp's inset).
            let far = table.xyz[0] + table.shape.half_extents()[0] - h[0].max(h[1]);
            let placed = state.obj.last().expect("knots")[0];
            assert!(
                (placed[0] - far).abs() < 1e-9,
                "box guessed at x {placed:?}, far edge {far}"
            );
            // A sole on the box's top puts the pelvis over the box where it now stands, not where
            // the scene first had it (x -0.45, y 0.55).
            let right = task.scene.channel_index("right_sole").expect("right_sole");
            // Interior knots: a switch knot sits between the stances of its two modes.
            let on_box: Vec<usize> = (0..p.layout.knots.len())
                .filter(|&k| {
                    let kn = &p.layout.knots[k];
                    kn.kind == crate::ik::plan::KnotKind::Interior
                        && kn.values[right] == ContactValue::Env { env_id: 20 }
                })
                .collect();
            assert!(!on_box.is_empty());
            for k in on_box {
                let (q, b) = (&state.q[k], state.obj[k][0]);
                assert!(
                    (q[0] - b[0]).abs() <= h[0] && (q[1] - b[1]).abs() <= h[1],
                    "knot {k}: pelvis at ({:.2}, {:.2}), box at ({:.2}, {:.2})",
                    q[0],
                    q[1],
                    b[0],
                    b[1]
                );
            }
        });
    }

    #[test]
    fn only_the_placement_stood_on_is_aimed_at_what_the_hands_reach_for() {
        let task = banana();
        // The box is set on the table, picked up again from the table top and set down once
        // more, then stood on to reach the banana.
        let src = BANANA_BOX_ON_TABLE.to_string()
            + "append_mode(plan, right_sole=())
append_mode(plan, right_sole=(2, 1))
append_mode(plan, left_sole=())
append_mode(plan, left_sole=(2, 1))
append_mode(plan, left_ee=(21, 1), right_ee=(23, 1))
append_mode(plan, box=())
walk(plan, 1)
append_mode(plan, box=(6, 2, 1))
append_mode(plan, left_ee=(), right_ee=())
append_mode(plan, right_sole=())
append_mode(plan, right_sole=(20, 1))
append_mode(plan, left_ee=(27, 1), right_ee=(29, 1))
return plan
";
        guessed(&task, &src, |p, plan, state| {
            let c = task
                .scene
                .object_channel(p.movables[0])
                .expect("box channel");
            // Where each placement sets the box: the interior knot of each mode that places it.
            let placed: Vec<f64> = (1..plan.modes.len())
                .filter(|&m| {
                    plan.modes[m - 1].values[c].is_free() && !plan.modes[m].values[c].is_free()
                })
                .filter_map(|m| {
                    p.layout.knots.iter().position(|kn| {
                        kn.mode == m && kn.kind == crate::ik::plan::KnotKind::Interior
                    })
                })
                .map(|k| state.obj[k][0][0])
                .collect();
            let table = &task.scene.objects[task.scene.object_index("table").expect("table")];
            let far = table.xyz[0] + table.shape.half_extents()[0] - 0.2;
            assert_eq!(placed.len(), 2);
            // The first is lifted again before anyone stands on it: set down near the robot, on
            // the table's near half; the second, stood on, at the far edge toward the banana.
            assert!(placed[0] < table.xyz[0], "{placed:?}");
            assert!((placed[1] - far).abs() < 1e-9, "{placed:?}, far edge {far}");
        });
    }
}
