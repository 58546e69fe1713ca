//! The trajectory optimisation, re-evaluated without the solver's residuals: momentum change
//! against the reported contact forces and gravity, forces inside their cones, contacts that
//! stay put through their phases, joint limits, the 50 Hz frames.

#[path = "../common/reference.rs"]
mod reference;
mod turn;

use std::path::PathBuf;

use robots::spatial::{Se3, Vec3};
use scenes::program::{Limits, evaluate};
use scenes::{ContactPlan, SceneLibrary, Task, TaskId};
use solver::to::{Report, Settings, Start, StartUsed};

fn task(id: &str) -> Task {
    SceneLibrary::builtin()
        .expect("builtin scenes")
        .task(&TaskId::parse(id).expect("id"))
        .expect("task")
}

fn plan(t: &Task, file: &str, modes: usize) -> ContactPlan {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/plans")
        .join(file);
    let src = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let (mut plan, _) = evaluate(&t.scene, &src, &Limits::default()).expect("the plan runs");
    plan.modes.truncate(modes);
    plan.sources.truncate(modes);
    plan
}

fn optimize(t: &Task, plan: &ContactPlan, model: &robots::Model) -> Report {
    optimize_with(t, plan, model, &Settings::default())
}

fn optimize_with(
    t: &Task,
    plan: &ContactPlan,
    model: &robots::Model,
    settings: &Settings,
) -> Report {
    let ik = solver::ik::check(&t.scene, model, plan, &solver::ik::Settings::default());
    assert!(ik.feasible, "{}", ik.feedback);
    let r = solver::to::optimize(&t.scene, model, plan, &t.goal().targets, &ik, settings)
        .expect("the TO starts");
    eprintln!(
        "{}: converged {} from the {} start ({} attempts) cost {:.4} (residual {:.4}, jerk {:.4}) iterations {} knots {} variables {} in {:.2} s",
        t.id,
        r.converged,
        r.start.name(),
        r.attempts,
        r.cost,
        r.residual,
        r.jerk,
        r.iterations,
        r.knots,
        r.variables,
        r.solve_time
    );
    r
}

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// The configuration of a frame, rebuilt from its SDK-ordered joint array.
fn frame_q(model: &robots::Model, r: &Report, f: &solver::to::Frame) -> Vec<f64> {
    let mut q = robots::config::neutral(model);
    q[..3].copy_from_slice(&f.root_pos);
    q[3..7].copy_from_slice(&f.root_quat_wxyz);
    for (name, x) in r.trajectory.joint_names.iter().zip(&f.joint_pos) {
        let j = model.joint_id(name).expect("joint");
        q[model.idx_q(j)] = *x;
    }
    q
}

/// Every physical claim of a converged report, checked from its knots and frames.
fn reevaluate(t: &Task, plan: &ContactPlan, model: &robots::Model, r: &Report) {
    assert!(r.converged, "{}", r.feedback);
    assert!((r.cost - r.residual - r.jerk).abs() < 1e-9 && r.jerk > 0.0 && r.residual >= 0.0);
    let weight = model.total_mass * 9.81;
    let mu = Settings::default().mu;
    let mut data = robots::Data::new(model);
    let mut cm = robots::Centroidal::new(model);
    let mut worst_momentum = 0.0f64;
    let sol = &r.solution;
    for k in 0..sol.len() - 1 {
        let (a, b) = (&sol[k], &sol[k + 1]);
        assert!((b.t - a.t - a.dt).abs() < 1e-9);
        let momentum =
            |q: &[f64], v: &[f64], data: &mut robots::Data, cm: &mut robots::Centroidal| {
                robots::forward_kinematics(model, data, q);
                robots::centroidal_map(model, data, cm);
                (&cm.map * nalgebra::DVector::from_column_slice(v), cm.com)
            };
        let (hb, _) = momentum(&b.q, &b.v, &mut data, &mut cm);
        let (ha, com) = momentum(&a.q, &a.v, &mut data, &mut cm);
        let mut force = Vec3::new(0.0, 0.0, -weight);
        let mut torque = Vec3::zeros();
        for f in a.forces.iter().filter(|f| f.on_object.is_none()) {
            // The point is on the robot: a corner or the origin of the channel's contact frame.
            let frame = model
                .contact_for_channel(&t.scene.channels[f.channel].name)
                .expect("contact frame");
            let pose: Se3 = frame.world_pose(&data.body_pose[frame.body]);
            let mut on_robot = vec![pose.trans];
            on_robot.extend(frame.corners(&data.body_pose[frame.body]));
            let p = v3(f.point);
            let gap = on_robot
                .iter()
                .map(|x| (x - p).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(gap < 1e-9, "knot {k}: a force acts {gap} m off the robot");
            force += v3(f.force);
            torque += (p - com).cross(&v3(f.force));
        }
        for r in 0..3 {
            worst_momentum = worst_momentum
                .max((hb[r] - ha[r] - a.dt * force[r]).abs() / model.total_mass)
                .max((hb[3 + r] - ha[3 + r] - a.dt * torque[r]).abs() / model.total_mass);
        }
        for f in &a.forces {
            let (n, fv) = (v3(f.normal), v3(f.force));
            let normal = fv.dot(&n);
            let tangent = (fv - n * normal).norm();
            assert!(
                normal >= -1e-3 * weight,
                "knot {k}: a contact pulls ({normal} N)"
            );
            // The pyramid of half-width μ along two axes lies inside the cone of √2 μ.
            assert!(
                tangent <= std::f64::consts::SQRT_2 * mu * normal + 1e-3 * weight,
                "knot {k}: {tangent} N tangential against {normal} N normal"
            );
        }
    }
    assert!(
        worst_momentum < 5e-3,
        "momentum balance off by {worst_momentum} m/s"
    );
    // The jerk part of eq. 3: w_j Σ ‖(a_k − a_{k−1}) / dt_k‖² dt_k over the 29 joints, the
    // last knot having no control.
    let w_j = Settings::default().w_jerk;
    let jerk: f64 = (1..sol.len() - 1)
        .map(|k| {
            let dt = sol[k].dt;
            (6..model.nv)
                .map(|j| ((sol[k].a[j] - sol[k - 1].a[j]) / dt).powi(2))
                .sum::<f64>()
                * dt
                * w_j
        })
        .sum();
    assert!(
        (jerk - r.jerk).abs() <= 1e-9 * (1.0 + jerk),
        "jerk {} against {jerk}",
        r.jerk
    );
    // Objects: Newton's law from the forces on them (support forces, and the palms' forces
    // on the robot, reversed).
    let mut worst_object = 0.0f64;
    for k in 0..sol.len() - 1 {
        let (a, b) = (&sol[k], &sol[k + 1]);
        for (s, &o) in movables(t).iter().enumerate() {
            let m = t.scene.objects[o].mass;
            let mut force = Vec3::new(0.0, 0.0, -m * 9.81);
            for f in &a.forces {
                if f.on_object == Some(o) {
                    force += v3(f.force);
                }
                if f.reaction_on == Some(o) {
                    force -= v3(f.force);
                }
            }
            for d in 0..3 {
                let dv = b.twists[s][d] - a.twists[s][d];
                worst_object = worst_object.max((dv - a.dt * force[d] / m).abs());
            }
        }
    }
    assert!(
        worst_object < 5e-3,
        "an object's momentum is off by {worst_object} m/s"
    );
    // Knots: the joint limits hold exactly (they are bounds of every step).
    for (k, ks) in r.solution.iter().enumerate() {
        for j in 0..model.njoints() {
            let x = ks.q[model.idx_q(j)];
            assert!(
                x >= model.lower[j] - 1e-9 && x <= model.upper[j] + 1e-9,
                "joint {j} at {x} at knot {k}"
            );
        }
    }
    // Frames: 50 Hz to the end, unit quaternions, limits, contacts that stay put.
    let tr = &r.trajectory;
    let total: f64 = r.durations.iter().sum();
    assert_eq!(tr.frames.len(), (total * 50.0 + 1e-9).floor() as usize + 1);
    assert_eq!(tr.joint_names, robots::g1::SDK_JOINT_ORDER);
    let mut held: [Option<(usize, Vec3)>; 4] = [None; 4];
    let mut worst_slip = 0.0f64;
    for (i, f) in tr.frames.iter().enumerate() {
        assert!((f.t - i as f64 / 50.0).abs() < 1e-9 || i + 1 == tr.frames.len());
        let qn: f64 = f.root_quat_wxyz.iter().map(|x| x * x).sum();
        assert!((qn - 1.0).abs() < 1e-9);
        let q = frame_q(model, r, f);
        for (name, (&x, &v)) in tr
            .joint_names
            .iter()
            .zip(f.joint_pos.iter().zip(&f.joint_vel))
        {
            let j = model.joint_id(name).expect("joint");
            // Between knots the limits are rows of the TO, met to its feasibility tolerance.
            let tol = solver::sqp::Settings::default().tol;
            assert!(
                x >= model.lower[j] - tol && x <= model.upper[j] + tol,
                "{name} at {x} at {:.3} s",
                f.t
            );
            assert!(
                v.abs() <= model.velocity_limit[j] + 1e-2,
                "{name} at {v} rad/s"
            );
        }
        robots::forward_kinematics(model, &mut data, &q);
        let movable = movables(t);
        for (c, name) in scenes::scene::ROBOT_CHANNELS.iter().enumerate() {
            let frame = model.contact_for_channel(name).expect("contact frame");
            let mut at = frame.world_pose(&data.body_pose[frame.body]).trans;
            // On a movable object the contact stays put in the object's frame.
            let held_object = plan.modes[f.mode].values[c]
                .env_id()
                .and_then(|e| t.scene.feature(e))
                .and_then(|feat| movable.iter().position(|&o| o == feat.object));
            if let Some(s) = held_object {
                let [w, _, _, z] = f.object_quat_wxyz[s];
                let yaw = 2.0 * z.atan2(w);
                let rel = at - v3(f.object_pos[s]);
                let (sn, cs) = yaw.sin_cos();
                at = Vec3::new(cs * rel.x + sn * rel.y, -sn * rel.x + cs * rel.y, rel.z);
            }
            held[c] = match (f.contact[c], held[c]) {
                (false, _) => None,
                (true, None) => Some((i, at)),
                (true, Some((start, p0))) => {
                    worst_slip = worst_slip.max((at - p0).norm());
                    Some((start, p0))
                }
            };
        }
    }
    // The solver's own measure of the same slip, by another route (phases by plan value).
    assert!(
        (r.contact_drift - worst_slip).abs() < 1e-9,
        "the report's contact drift {} against {worst_slip}",
        r.contact_drift
    );
    assert!(
        worst_slip < 0.01,
        "a contact moved {worst_slip} m during its phase"
    );
    // Body velocities: the frame's configuration moved along its own velocity by ±ε, through
    // forward kinematics alone (no Jacobian), differenced.
    assert_eq!(
        tr.body_names.len(),
        30,
        "the pelvis and the 29 joints' links"
    );
    let mut worst_vel = 0.0f64;
    let (mut dp, mut dm) = (robots::Data::new(model), robots::Data::new(model));
    let eps = 1e-6;
    for f in &tr.frames {
        let q = frame_q(model, r, f);
        let quat = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f.root_quat_wxyz[0],
            f.root_quat_wxyz[1],
            f.root_quat_wxyz[2],
            f.root_quat_wxyz[3],
        ));
        // The tangent: base twist in the base frame, then the joints.
        let lin = quat.inverse() * v3(f.root_lin_vel);
        let ang = quat.inverse() * v3(f.root_ang_vel);
        let mut v = vec![0.0; model.nv];
        v[..3].copy_from_slice(&[lin.x, lin.y, lin.z]);
        v[3..6].copy_from_slice(&[ang.x, ang.y, ang.z]);
        for (name, x) in tr.joint_names.iter().zip(&f.joint_vel) {
            v[model.idx_v(model.joint_id(name).expect("joint"))] = *x;
        }
        let step = |sign: f64, data: &mut robots::Data| {
            let dv: Vec<f64> = v.iter().map(|x| sign * eps * x).collect();
            let mut qs = vec![0.0; model.nq];
            robots::config::integrate(model, &q, &dv, &mut qs);
            robots::forward_kinematics(model, data, &qs);
        };
        step(1.0, &mut dp);
        step(-1.0, &mut dm);
        for i in 0..tr.body_names.len() {
            let (p, m) = (&dp.body_pose[i], &dm.body_pose[i]);
            let fd = (p.trans - m.trans) / (2.0 * eps);
            worst_vel = worst_vel.max((fd - v3(f.body_lin_vel[i])).norm());
            // The skew part of R₊ R₋ᵀ = exp(2ε [ω]×) is sin(2ε|ω|) ω/|ω| (acos of the trace
            // would lose half the digits at this angle).
            let r = p.rot * m.rot.transpose();
            let omega = Vec3::new(
                r[(2, 1)] - r[(1, 2)],
                r[(0, 2)] - r[(2, 0)],
                r[(1, 0)] - r[(0, 1)],
            ) / (4.0 * eps);
            worst_vel = worst_vel.max((omega - v3(f.body_ang_vel[i])).norm());
        }
    }
    assert!(
        worst_vel < 1e-5,
        "a body's velocity is {worst_vel} off the derivative of its pose"
    );
    eprintln!(
        "re-evaluated: momentum within {worst_momentum:.2e} m/s, contacts within {worst_slip:.4} m, body velocities within {worst_vel:.4}"
    );
}

fn movables(t: &Task) -> Vec<usize> {
    (0..t.scene.objects.len())
        .filter(|&o| t.scene.objects[o].is_movable())
        .collect()
}

/// The TO problem of the first `modes` modes of the PPP2 reference plan and its warm start.
fn warm_start<'a>(
    t: &'a Task,
    model: &'a robots::Model,
    modes: usize,
) -> (solver::to::Problem<'a>, solver::to::problem::State) {
    setup(t, &plan(t, "parkour_pick_place_2.py", modes), model)
}

/// The TO's problem and warm start for `plan`, which the check must find feasible.
fn setup<'a>(
    t: &'a Task,
    plan: &ContactPlan,
    model: &'a robots::Model,
) -> (solver::to::Problem<'a>, solver::to::problem::State) {
    let ik = solver::ik::check(&t.scene, model, plan, &solver::ik::Settings::default());
    assert!(ik.feasible, "{}", ik.feedback);
    solver::to::setup(
        &t.scene,
        model,
        plan,
        &t.goal().targets,
        &ik,
        &Settings::default(),
    )
    .expect("the TO starts")
}

/// Frames of the warm start (the kinematic check's knots, held between them) keep the feet
/// put; moving the root by 5 cm in one frame of the double stance makes both soles slide by
/// that much, and the drift says so, where and when.
#[test]
fn a_contact_sliding_between_knots_is_measured_on_the_frames() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let (problem, st) = warm_start(&t, &model, 3);
    let mut tr = solver::to::trajectory::resample(&problem, &st, solver::to::FPS);
    let still = solver::to::trajectory::contact_drift(&problem, &tr).expect("held contacts");
    assert!(still.distance < 5e-3, "{still:?}");
    // A frame of mode 0 (both soles on the floor) after its first.
    let i = tr
        .frames
        .iter()
        .rposition(|f| f.mode == 0 && f.contact[0] && f.contact[1])
        .expect("a double-stance frame");
    assert!(i > 0);
    tr.frames[i].root_pos[0] += 0.05;
    let d = solver::to::trajectory::contact_drift(&problem, &tr).expect("held contacts");
    assert!((d.distance - 0.05).abs() < 5e-3, "{d:?}");
    assert!(d.channel.ends_with("_sole") && d.mode == 0, "{d:?}");
    assert!((d.t - tr.frames[i].t).abs() < 1e-12, "{d:?}");
}

/// Sticking rows: with the robot carried bodily forward at 0.2 m/s through an interval of
/// the double stance, the soles' corners are displaced by v·dt/2 at its midpoint, and that is
/// what the interval's sticking rows read.
#[test]
fn sticking_rows_read_a_contact_moving_between_knots() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let (problem, mut st) = warm_start(&t, &model, 3);
    let k = 1; // inside mode 0, both soles on the floor
    assert_eq!(problem.pinned[k].len(), 2, "{:?}", problem.pinned[k]);
    let sticking = |st: &solver::to::problem::State| -> Vec<f64> {
        let (rows, _) = solver::sqp::Nlp::values(&problem, st).expect("values");
        rows.iter()
            .filter(|r| r.label.knot == k && r.label.what == solver::ik::What::Dynamics("sticking"))
            .map(|r| r.value)
            .collect()
    };
    let still = sticking(&st);
    assert_eq!(still.len(), 2 * 9, "three corners of each sole");
    let (v, dt) = (0.2, problem.dt(&st, k));
    carry_forward(&mut st, k, v);
    each_point_moved(&sticking(&st), v * dt / 2.0);
}

/// The robot carried bodily at `v` (m/s, along the pelvis's x) through interval `k`: every
/// velocity and acceleration zero but the base's forward one.
fn carry_forward(st: &mut solver::to::problem::State, k: usize, v: f64) {
    st.v[k].iter_mut().for_each(|x| *x = 0.0);
    st.a[k].iter_mut().for_each(|x| *x = 0.0);
    st.v[k][0] = v;
}

/// Sticking rows, three per point: each point's row reads a displacement of length `d`.
fn each_point_moved(rows: &[f64], d: f64) {
    for point in rows.chunks(3) {
        let got = point.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((got - d).abs() < 1e-9, "{got} against {d}");
    }
}

/// Palms on a held box stick in the box's frame: carried bodily forward at 0.2 m/s through an
/// interval of the lift, the robot's palms read v·dt/2 against a box at rest, and nothing
/// once the box moves along with them.
#[test]
fn palms_stick_in_the_frame_of_the_object_they_hold() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let (problem, mut st) = warm_start(&t, &model, 5);
    let palms: Vec<usize> = ["left_ee", "right_ee"]
        .iter()
        .map(|n| t.scene.channel_index(n).expect("palm"))
        .collect();
    // An interval of the last mode, where the palms hold the lifted box.
    let k = (0..problem.pinned.len())
        .rev()
        .find(|&k| {
            problem.pinned[k]
                .iter()
                .filter(|x| x.holder.is_some())
                .count()
                == 2
        })
        .expect("an interval with both palms on the box");
    let palm_rows = |st: &solver::to::problem::State| -> Vec<f64> {
        let (rows, _) = solver::sqp::Nlp::values(&problem, st).expect("values");
        rows.iter()
            .filter(|r| {
                r.label.knot == k
                    && r.label.what == solver::ik::What::Dynamics("sticking")
                    && r.label.channel.is_some_and(|c| palms.contains(&c))
            })
            .map(|r| r.value)
            .collect()
    };
    let (v, dt) = (0.2, problem.dt(&st, k));
    carry_forward(&mut st, k, v);
    for s in 0..st.w[k].len() {
        st.w[k][s] = [0.0; 4];
        st.w[k + 1][s] = [0.0; 4];
    }
    let against_rest = palm_rows(&st);
    assert_eq!(against_rest.len(), 6, "a palm's origin each");
    each_point_moved(&against_rest, v * dt / 2.0);
    // The box moving with the palms: the same world displacement as the pelvis's.
    let q = &st.kin.q[k];
    let r = robots::spatial::quat_wxyz_to_matrix(q[3], q[4], q[5], q[6]);
    let along = r * Vec3::new(v, 0.0, 0.0);
    for s in 0..st.w[k].len() {
        st.w[k][s] = [along.x, along.y, along.z, 0.0];
        st.w[k + 1][s] = st.w[k][s];
    }
    let carried = palm_rows(&st);
    assert!(carried.iter().all(|x| x.abs() < 1e-9), "{carried:?}");
}

/// A step with the box at rest: standing, one foot lifted, set down again.
#[test]
#[ignore = "slow: a 3-mode TO (PPP2's first step), 35-44 s in the test build, run by bench/slow-tests"]
fn a_step_converges_and_its_physics_holds() {
    step_with(&Settings::default());
}

/// The same step and the same physical checks, solved by the interior point.
#[test]
fn a_step_converges_by_the_interior_point_and_its_physics_holds() {
    step_with(&Settings {
        method: solver::to::Method::InteriorPoint,
        ..Settings::default()
    });
}

/// The kinematic check's and the TO's verdicts on `plan` in `t`'s room and in the room turned
/// by each of `turns`: what differs (the verdicts, or a cost off by more than 1 % of the room
/// as written's; the polish stops where a tenth of a percent is left to gain).
fn frame_differences(t: &Task, plan: &ContactPlan, turns: &[turn::Turn]) -> Vec<String> {
    let model = robots::g1::model();
    let ik_settings = solver::ik::Settings::default();
    let settings = Settings {
        method: solver::to::Method::InteriorPoint,
        ..Settings::default()
    };
    let verdict = |t: &Task, plan: &ContactPlan| {
        let ik = solver::ik::check(&t.scene, &model, plan, &ik_settings);
        let to = ik.feasible.then(|| {
            solver::to::optimize(&t.scene, &model, plan, &t.goal().targets, &ik, &settings)
                .expect("the TO starts")
        });
        (ik.feasible, to)
    };
    let (feasible, to) = verdict(t, plan);
    let mut out = Vec::new();
    for turn in turns {
        let turned = Task {
            scene: turn.scene(&t.scene),
            ..t.clone()
        };
        let turned_plan = turn.plan(&t.scene, plan);
        let (feasible_t, to_t) = verdict(&turned, &turned_plan);
        if feasible_t != feasible {
            out.push(format!(
                "{} turned {turn:?}: the check's verdict {feasible_t}",
                t.id
            ));
        }
        let (Some(a), Some(b)) = (&to, &to_t) else {
            continue;
        };
        eprintln!(
            "{} turned {turn:?}: converged {} / {}, cost {:.5} / {:.5}, iterations {} / {}",
            t.id, a.converged, b.converged, a.cost, b.cost, a.iterations, b.iterations
        );
        if b.converged != a.converged {
            out.push(format!(
                "{} turned {turn:?}: converged {}: {}",
                t.id, b.converged, b.feedback
            ));
        } else if (b.cost - a.cost).abs() > 0.01 * a.cost.abs() {
            out.push(format!(
                "{} turned {turn:?}: cost {} against {}",
                t.id, b.cost, a.cost
            ));
        }
    }
    out
}

/// Turns by half and quarter turns with shifts of a few metres (the rooms are a few metres
/// across), and the identity shifted.
fn turns() -> Vec<turn::Turn> {
    [
        (2, [2.0, 1.5]),
        (1, [-1.0, 3.0]),
        (3, [0.5, -2.5]),
        (0, [3.0, 3.0]),
    ]
    .into_iter()
    .map(|(quarters, shift)| turn::Turn { quarters, shift })
    .collect()
}

/// PPP2's first step in its room and turned: the same verdict and cost (the default set
/// keeps one plan; the ignored test takes every reference plan).
#[test]
fn a_step_is_the_same_in_a_turned_and_shifted_room() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let p = plan(&t, "parkour_pick_place_2.py", 3);
    let differences = frame_differences(&t, &p, &turns()[..2]);
    assert!(differences.is_empty(), "{differences:#?}");
}

/// The first five modes of each reference plan (steps, grasps, lifts), turned and shifted.
#[test]
#[ignore = "slow: 8 plans × 5 rooms of 5-mode TOs, minutes in the test build, run by bench/slow-tests"]
fn every_reference_plan_is_the_same_in_turned_and_shifted_rooms() {
    let differences: Vec<String> = reference::PLANS
        .iter()
        .flat_map(|&(id, file)| {
            let t = task(id);
            frame_differences(&t, &plan(&t, file, 5), &turns())
        })
        .collect();
    assert!(differences.is_empty(), "{differences:#?}");
}

fn step_with(settings: &Settings) {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let p = plan(&t, "parkour_pick_place_2.py", 3);
    let r = optimize_with(&t, &p, &model, settings);
    reevaluate(&t, &p, &model, &r);
    assert_eq!(r.knots, 4 * 3 + 1);
    assert!(
        r.trajectory
            .frames
            .iter()
            .any(|f| !f.contact[0] || !f.contact[1]),
        "a foot leaves the floor"
    );
}

/// A step, the palms on the box, the box lifted off the floor: the palms squeeze it enough
/// for friction to carry its weight.
#[test]
#[ignore = "slow: a 5-mode TO (PPP2 through the lift), 37-66 s in the test build, run by bench/slow-tests"]
fn lifting_the_box_converges_and_its_physics_holds() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let p = plan(&t, "parkour_pick_place_2.py", 5);
    let r = optimize(&t, &p, &model);
    reevaluate(&t, &p, &model, &r);
    // In the last mode the box hangs between the palms (Newton's law on it is checked above,
    // with the palms' forces inside their cones): nothing supports it, and as it starts and
    // ends the mode at rest, the palms' impulse over the mode is its weight's.
    let box_o = t.scene.object_index("white_box").expect("box");
    let s = movables(&t).iter().position(|&o| o == box_o).expect("slot");
    let lifted: Vec<_> = r.solution.iter().filter(|k| k.mode == 4).collect();
    assert!(
        lifted
            .iter()
            .all(|k| k.forces.iter().all(|f| f.on_object != Some(box_o)))
    );
    let impulse: f64 = lifted
        .iter()
        .map(|k| {
            let up: f64 = k
                .forces
                .iter()
                .filter(|f| f.reaction_on == Some(box_o))
                .map(|f| -f.force[2])
                .sum();
            up * k.dt
        })
        .sum();
    let span: f64 = lifted.iter().map(|k| k.dt).sum();
    let weight = t.scene.objects[box_o].mass * 9.81;
    let last = r.solution.last().expect("knots");
    assert!(
        last.twists[s].iter().all(|w| w.abs() < 5e-3),
        "{:?}",
        last.twists[s]
    );
    assert!(
        (impulse - weight * span).abs() < 0.05 * weight * span,
        "the palms give {impulse} N s against the weight's {} N s",
        weight * span
    );
}

/// The whole plan `file` of task `id`, optimised and re-evaluated frame by frame; then each
/// `(object, support)` pair has the object resting on the top of the support where the
/// support ends, inside it (the goal's discrete part). Each object's distance from the goal's
/// point, if it has one (a terminal cost, not a constraint), is printed.
fn whole_plan(id: &str, file: &str, modes: usize, rests: &[(&str, &str)]) -> Report {
    whole_plan_with(id, file, modes, rests, &Settings::default())
}

/// [`whole_plan`] with other TO settings than the defaults.
fn whole_plan_with(
    id: &str,
    file: &str,
    modes: usize,
    rests: &[(&str, &str)],
    settings: &Settings,
) -> Report {
    let t = task(id);
    let model = robots::g1::model();
    let p = plan(&t, file, usize::MAX);
    assert_eq!(p.modes.len(), modes);
    let r = optimize_with(&t, &p, &model, settings);
    reevaluate(&t, &p, &model, &r);
    let last = r.trajectory.frames.last().expect("frames");
    let slot = |name: &str| {
        let o = t.scene.object_index(name).expect("object");
        (o, movables(&t).iter().position(|&m| m == o))
    };
    for &(object, support) in rests {
        let (o, s) = slot(object);
        let end = last.object_pos[s.expect("a movable object")];
        // A movable support (a box on a box) is where it ends, not where the scene puts it.
        let (si, ss) = slot(support);
        let mut support = t.scene.objects[si].clone();
        if let Some(ss) = ss {
            support.xyz = last.object_pos[ss];
        }
        let top = support.top_z();
        let half = t.scene.objects[o].xyz[2] - t.scene.objects[o].bottom_z();
        assert!(
            (end[2] - half - top).abs() < 0.01,
            "{object} ends at z {} on a top at {top}",
            end[2]
        );
        assert!(
            support.top_contains_xy(end[0], end[1], 0.0),
            "{object} ends at {end:?}, off the top of {} at {:?}",
            support.name,
            support.xyz
        );
        let xyz = t.goal().targets.iter().find_map(|g| match g {
            scenes::scene::Target::ObjectXyz { object, xyz } if *object == o => Some(*xyz),
            _ => None,
        });
        if let Some(xyz) = xyz {
            let off = (v3(end) - v3(xyz)).norm();
            eprintln!("{object} ends {off:.3} m from the goal's point");
        }
    }
    r
}

/// [`whole_plan`] from the check's knots ([`Start::Check`]): for the plans whose balanced start
/// does not converge, where the default start's first solve only fails before this one runs
/// (the same knots, the same settings: `to::optimize`).
fn whole_plan_from_check(id: &str, file: &str, modes: usize, rests: &[(&str, &str)]) -> Report {
    let settings = Settings {
        start: Start::Check,
        ..Settings::default()
    };
    let r = whole_plan_with(id, file, modes, rests, &settings);
    assert_eq!((r.start, r.attempts), (StartUsed::Check, 1));
    r
}

/// [`whole_plan`] with the default start, which must answer from the balanced start in one
/// solve.
fn whole_plan_from_balanced(id: &str, file: &str, modes: usize, rests: &[(&str, &str)]) -> Report {
    let r = whole_plan(id, file, modes, rests);
    assert_eq!(
        (r.start, r.attempts),
        (StartUsed::Balanced, 1),
        "the start that answered"
    );
    r
}

/// A whole reference plan: two steps, the grasp, the lift, ten steps carrying the box across
/// the room, the place on the far table and the release (29 modes, 117 knots).
#[test]
#[ignore = "slow: a 117-knot TO, 197 s release, run by bench/slow-tests"]
fn the_long_carry_converges_and_its_physics_holds() {
    whole_plan(
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place.py",
        29,
        &[("box", "table")],
    );
}

/// A whole reference plan: three steps to box_1, the grasp, the lift, one step, the place on
/// wall_left's top, the release; four steps to box_2, the same onto wall_right's top; five
/// steps on, then out onto the exit (41 modes, 165 knots, 28,148 variables): 29 iterations
/// from the balanced start, 351 s release.
#[test]
#[ignore = "slow: a 165-knot TO, 351 s release, run by bench/slow-tests"]
fn the_way_through_the_clutter_converges_and_its_physics_holds() {
    whole_plan_from_balanced(
        "move_through_clutter/default/reach_exit",
        "move_through_clutter.py",
        41,
        &[("box_1", "wall_left"), ("box_2", "wall_right")],
    );
}

/// A whole reference plan: the grasp, two steps carrying the box, the step-up onto table_low
/// with the box held, one step on it, the place on the platform (15 modes). Its
/// double-support mode of the step-up needs more than 3 s to keep the contacts in place.
/// The cheapest whole reference plan (160-165 s in the test build), so the one TO solve of
/// the default test set; the other solves are ignored as slow and run by bench/slow-tests.
#[test]
fn the_step_up_carrying_the_box_converges_and_its_physics_holds() {
    whole_plan(
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1.py",
        15,
        &[("box", "platform")],
    );
}

/// A whole reference plan: one step, the grasp, the lift, two steps carrying the box so that
/// both soles reach table_short, the 0.725 m step-up onto it with the box held, one step on
/// it, the place on table_tall and the release (17 modes). Its earlier version stepped only
/// the right foot, and the TO ended infeasible from either start with the left sole pulled
/// 0.11–0.15 m off its start stance; stepping both feet to the table, it converges from the
/// balanced start.
#[test]
#[ignore = "slow: a 69-knot TO, 443-482 s in the test build, run by bench/slow-tests"]
fn the_step_up_onto_table_short_carrying_the_box_converges_and_its_physics_holds() {
    whole_plan_from_balanced(
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
        17,
        &[("white_box", "table_tall")],
    );
}

/// A whole reference plan: one step, the grasp, the lift, two steps carrying the box, the
/// 0.70 m step-up onto the table with the box held (right foot, then left), the place on the
/// table top and the release (15 modes, 61 knots). Its earlier version set the box on the
/// table first and climbed with both palms on the table top, and its TO ended infeasible
/// with a palm off the top where the palms went down. Carried up as in PPP2 it converges
/// from the check's knots; from the balanced start it does not (100 iterations), and the
/// default start falls back to the check's knots. The test starts from those knots, as the
/// under-table plan's does: `to::run_attempts`'s tests cover the fallback.
#[test]
#[ignore = "slow: a 61-knot TO, 464 s in the test build, run by bench/slow-tests"]
fn the_climb_onto_the_table_carrying_the_box_converges_and_its_physics_holds() {
    whole_plan_from_check(
        "climb_table_box/default/on_table_with_box",
        "climb_table_box.py",
        15,
        &[("box", "table")],
    );
}

/// A whole reference plan: two steps, the grasp, the lift, three steps carrying the box, the
/// place on the table top, the palm-assisted climb onto the table, the step onto the box
/// (0.30 m up) without the hands, the two-palm grasp of the banana and its lift off the shelf
/// (27 modes, 109 knots). Its earlier version climbed onto the box with both palms on the
/// box's top; from the check's knots that TO ended infeasible after 71 iterations (875 s
/// release), the left palm 3.6 cm off the box top in mode 21.
#[test]
#[ignore = "slow: a 109-knot TO, 343 s release, run by bench/slow-tests"]
fn the_banana_grasped_from_atop_the_box_converges_and_its_physics_holds() {
    whole_plan_from_balanced(
        "banana/default/grasp_banana",
        "banana.py",
        27,
        &[("box", "table")],
    );
}

/// A whole reference plan: four steps in, the grasp low under the table top, the lift, three
/// steps back pulling the box out, the place on the table top and the release (19 modes).
/// From the balanced start it ends infeasible (the right sole 4.7 mm off at mode 16 after
/// 100 iterations) and the default start falls back to the check's knots, which converge.
/// The test starts from those knots: the failing first solve was the longest part of CI's
/// longest test.
#[test]
#[ignore = "slow: a 77-knot TO, 324 s release, run by bench/slow-tests"]
fn the_box_from_under_the_table_converges_and_its_physics_holds() {
    whole_plan_from_check(
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place.py",
        19,
        &[("box", "table_top")],
    );
}

/// A whole reference plan: three steps to box_b, the grasp, the lift, three steps, the place
/// on box_a, the release; the same for box_c onto box_b (33 modes, 133 knots). From the plain
/// check's knots it ends infeasible (the right palm 8.7 cm from box_b at its grasp); the
/// default start, the check with the CoM 2 cm inside the support, converges: 34 iterations,
/// 939 s in the test build.
#[test]
#[ignore = "slow: a 133-knot TO, 939 s in the test build, run by bench/slow-tests"]
fn the_tower_of_three_boxes_converges_from_a_balanced_start_and_its_physics_holds() {
    whole_plan_from_balanced(
        "box_stacking/default/stack_three",
        "box_stacking.py",
        33,
        &[("box_b", "box_a"), ("box_c", "box_b")],
    );
}

/// A contact row names the span its contact is held over when that is more than one mode: in
/// the PPP2 reference plan the left sole stands where the scene starts it through the first
/// step (right foot) and the grasp, until the second walk lifts it in mode 7.
#[test]
fn a_contact_held_over_several_modes_is_named_with_its_span() {
    let t = task("parkour_pick_place_2/default/place_box_on_table");
    let model = robots::g1::model();
    let (p, st) = warm_start(&t, &model, usize::MAX);
    let (rows, _) = solver::sqp::Nlp::linearize(&p, &st);
    let text = |channel: &str, knot: usize| {
        let c = t.scene.channel_index(channel).expect("channel");
        let r = rows
            .iter()
            .find(|r| {
                r.label.what == solver::ik::What::Reach
                    && r.label.channel == Some(c)
                    && r.label.knot == knot
            })
            .expect("a reach row");
        solver::to::describe_row(&p, &st, r)
    };
    let left = text("left_sole", 0);
    assert!(
        left.starts_with("reach of left_sole in mode 0, violated by")
            && left.ends_with("(left_sole holds that contact from mode 0 to mode 6)"),
        "{left}"
    );
    // The right sole lifts in mode 1: its first stance is mode 0's alone.
    let right = text("right_sole", 0);
    assert!(!right.contains("holds that contact"), "{right}");
    // The palms hold the box from the grasp (mode 3) to the release (mode 16), whose switch
    // knot belongs to the release.
    let palm = text("left_ee", 4 * 16);
    assert!(
        palm.ends_with("(left_ee holds that contact from mode 3 to mode 15)"),
        "{palm}"
    );
}

/// The most violated start row at `st` among those `keep` takes, and its feedback phrase.
fn worst_start(
    p: &solver::to::Problem,
    st: &solver::to::problem::State,
    keep: impl Fn(&solver::ik::problem::Row) -> bool,
) -> (solver::ik::problem::Row, String) {
    let (rows, _) = solver::sqp::Nlp::linearize(p, st);
    let row = rows
        .into_iter()
        .filter(|r| r.label.what == solver::ik::What::Start && keep(r))
        .max_by(|a, b| a.violation().total_cmp(&b.violation()))
        .expect("start rows");
    let text = solver::to::describe_row(p, st, &row);
    (row, text)
}

/// A start the TO pulls ahead of the scene's says the steps fall short, one it pulls behind
/// that they carry too far, and both blame the first step (the walk to change).
#[test]
fn a_start_moved_along_the_heading_reads_as_steps_short_or_past() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/scenes");
    let lib = SceneLibrary::with_dirs(&[dir]).expect("fixture scenes");
    let t = lib
        .task(&TaskId::parse("step_forward/default/stand_forward").expect("id"))
        .expect("task");
    let plan = plan(&t, "step_forward.py", usize::MAX);
    let model = robots::g1::model();
    let (p, st) = setup(&t, &plan, &model);
    let yaw = t.scene.robot.base_yaw;
    for (shift, side, fall) in [(0.25, "ahead of", "short of"), (-0.25, "behind", "past")] {
        let mut moved = st.clone();
        moved.kin.q[0][0] += shift * yaw.cos();
        moved.kin.q[0][1] += shift * yaw.sin();
        let (start, text) = worst_start(&p, &moved, |_| true);
        assert!(start.violation() > 0.1, "{}", start.violation());
        assert!(
            text.contains(&format!(
                "the base begins 0.25 m {side} where the scene puts it"
            )) && text.contains(&format!("steps fall {fall} its contacts")),
            "{text}"
        );
        // Mode 1 lifts the first sole.
        assert_eq!(solver::to::blamed_mode(&p, &plan, &start), 1);
    }
    // Sideways, it says which side and nothing of the steps' length.
    let mut moved = st.clone();
    moved.kin.q[0][0] -= 0.2 * yaw.sin();
    moved.kin.q[0][1] += 0.2 * yaw.cos();
    let (_, text) = worst_start(&p, &moved, |r| r.label.channel.is_none());
    assert!(
        text.contains("the base begins 0.20 m to the left of where the scene puts it")
            && !text.contains("short")
            && !text.contains("past"),
        "{text}"
    );
    // Turned 0.3 rad about the vertical in place: the heading row, in degrees.
    let mut turned = st.clone();
    let (w, x, y, z) = {
        let q = &st.kin.q[0];
        (q[3], q[4], q[5], q[6])
    };
    let (c, s) = (0.15f64.cos(), 0.15f64.sin());
    // (c, 0, 0, s) ⊗ (w, x, y, z).
    turned.kin.q[0][3..7].copy_from_slice(&[
        c * w - s * z,
        c * x - s * y,
        c * y + s * x,
        c * z + s * w,
    ]);
    let (_, text) = worst_start(&p, &turned, |r| r.label.channel.is_none());
    assert!(
        text.contains("the base begins turned 17 degrees from the scene's start heading"),
        "{text}"
    );
}

/// A resting object the TO pulls toward the robot at the start says the palms fall short of
/// it, one it pushes away that the plan comes too close, and both blame the grasp.
#[test]
fn a_resting_object_moved_at_the_start_reads_as_palms_short_or_too_close() {
    let t = task("under_table_pick_place/default/box_from_under_table");
    // Four steps in (modes 1 to 8), the grasp (mode 9), the lift.
    let plan = plan(&t, "under_table_pick_place.py", 11);
    let model = robots::g1::model();
    let (p, st) = setup(&t, &plan, &model);
    let c = t.scene.channel_index("box").expect("box channel");
    let o = t.scene.object_index("box").expect("box");
    let slot = p
        .kin
        .movables
        .iter()
        .position(|&m| m == o)
        .expect("movable");
    let ph = p.kin.layout.knot_phase[0][c].expect("the box rests at the start");
    let face = p.kin.layout.knots[0].values[c]
        .env_id()
        .and_then(|e| p.kin.face(e))
        .expect("its support face");
    assert!(
        face.slot.is_none(),
        "the floor is fixed: its frame is the world's"
    );
    let (at, base) = (v3(t.scene.objects[o].xyz), v3(t.scene.robot.base_xyz));
    let mut to_robot = base - at;
    to_robot.z = 0.0;
    let to_robot = to_robot.normalize();
    for (sign, says) in [
        (
            1.0,
            "begins 0.20 m nearer the robot than the scene puts it, so the palms fall short",
        ),
        (
            -1.0,
            "begins 0.20 m farther from the robot than the scene puts it, so the plan comes too close",
        ),
    ] {
        let d = to_robot * (0.2 * sign);
        let mut moved = st.clone();
        moved.kin.phase[ph][0] += d.dot(&face.u);
        moved.kin.phase[ph][1] += d.dot(&face.v);
        for a in 0..2 {
            moved.kin.obj[0][slot][a] += d[a];
        }
        let (start, text) = worst_start(&p, &moved, |r| r.label.channel == Some(c));
        assert!(start.violation() > 0.1, "{}", start.violation());
        assert!(text.contains(says), "{text}");
        assert_eq!(solver::to::blamed_mode(&p, &plan, &start), 9, "{text}");
    }
}
