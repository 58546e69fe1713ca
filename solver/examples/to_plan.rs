//! Runs the kinematic check and the TO on one reference plan and prints the verdicts and, per
//! contact of each palm, how far it turns about the face normal over the 50 Hz frames:
//! `cargo run --release -p solver --example to_plan -- TASK FILE`.

use robots::spatial::{Se3, Vec3, unit_quaternion_wxyz};
use scenes::program::{Limits, evaluate};
use scenes::{ChannelKind, ContactPlan, SceneLibrary, Task, TaskId};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(id), Some(file)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: to_plan TASK FILE");
        std::process::exit(2);
    };
    let fail = |what: String| -> ! {
        eprintln!("to_plan: {what}");
        std::process::exit(2);
    };
    // SCENES=DIR adds a scene directory to the builtin scenes (as `--scenes` does).
    let lib = match std::env::var_os("SCENES") {
        Some(dir) => SceneLibrary::with_dirs(&[dir]),
        None => SceneLibrary::builtin(),
    }
    .unwrap_or_else(|e| fail(format!("scenes: {e}")));
    let tid = TaskId::parse(id).unwrap_or_else(|e| fail(format!("task {id}: {e}")));
    let task = lib
        .task(&tid)
        .unwrap_or_else(|e| fail(format!("task {id}: {e}")));
    let src = std::fs::read_to_string(file).unwrap_or_else(|e| fail(format!("{file}: {e}")));
    let (mut plan, _) = evaluate(&task.scene, &src, &Limits::default())
        .unwrap_or_else(|e| fail(format!("{file}: {e}")));
    // MODES=n keeps the first n modes (for tuning on a prefix).
    if let Some(n) = std::env::var("MODES").ok().and_then(|v| v.parse().ok()) {
        plan.modes.truncate(n);
    }
    let mut settings = solver::to::Settings::default();
    if let Some(n) = std::env::var("ITERS").ok().and_then(|v| v.parse().ok()) {
        settings.sqp.max_iter = n;
        settings.nlp.max_iter = n;
    }
    // METHOD=ipm solves with the interior point, METHOD=sqp with the penalty SQP.
    match std::env::var("METHOD").as_deref() {
        Ok("ipm") => settings.method = solver::to::Method::InteriorPoint,
        Ok("sqp") => settings.method = solver::to::Method::Sqp,
        _ => {}
    }
    // MU=x sets the interior point's first barrier parameter.
    if let Some(x) = std::env::var("MU").ok().and_then(|v| v.parse().ok()) {
        settings.nlp.mu_init = x;
    }
    // RHO=x sets the interior point's L1 weight.
    if let Some(x) = std::env::var("RHO").ok().and_then(|v| v.parse().ok()) {
        settings.nlp.rho = x;
    }
    // QP=clarabel solves the TO's QPs with clarabel instead of the structured interior point.
    settings.sqp.structured = std::env::var("QP").map_or(true, |v| v != "clarabel");
    // ACTIVE=1 solves each QP from its predicted active set first (`sqp::Settings::active_set`).
    settings.sqp.active_set = std::env::var_os("ACTIVE").is_some();
    // KNOTS=n sets the knots per mode.
    if let Some(n) = std::env::var("KNOTS").ok().and_then(|v| v.parse().ok()) {
        settings.knots_per_mode = n;
    }
    // T_MAX=s sets the longest mode.
    if let Some(t) = std::env::var("T_MAX").ok().and_then(|v| v.parse().ok()) {
        settings.t_max = t;
    }
    // DUR_DAMP=x sets the durations' relative damping.
    if let Some(x) = std::env::var("DUR_DAMP").ok().and_then(|v| v.parse().ok()) {
        settings.duration_damping = x;
    }
    // STICKING=0 leaves out the sticking rows (for comparison).
    settings.sticking = std::env::var("STICKING").map_or(true, |v| v != "0");
    // START=check starts from the check's knots alone, BALANCE=m from the balanced check
    // with margin m alone; by default the balanced start, then the check's on failure.
    if std::env::var("START").is_ok_and(|v| v == "check") {
        settings.start = solver::to::Start::Check;
    }
    if let Some(m) = std::env::var("BALANCE").ok().and_then(|v| v.parse().ok()) {
        settings.start = solver::to::Start::Balanced(m);
    }
    let ik_settings = solver::ik::Settings::default();
    let model = robots::g1::model();
    let ik = solver::ik::check(&task.scene, &model, &plan, &ik_settings);
    eprintln!("ik: feasible {} in {:.2} s", ik.feasible, ik.solve_time);
    // WORST=1 solves once, from the balanced check when the start names one and it is
    // feasible; without it `optimize` runs that check itself.
    let worst = std::env::var_os("WORST").is_some();
    let first = match settings.start {
        solver::to::Start::Balanced(m) | solver::to::Start::BalancedThenCheck(m) if worst => {
            solver::ik::balanced(&task.scene, &model, &plan, &ik_settings, m)
        }
        _ => None,
    };
    let worst_ik = first.as_ref().unwrap_or(&ik);
    let targets = &task.goal().targets;
    if let Ok((p, _)) = solver::to::setup(&task.scene, &model, &plan, targets, worst_ik, &settings)
    {
        let counts: Vec<usize> = p.forces.iter().map(|f| f.len()).collect();
        eprintln!(
            "force points per knot: {counts:?}; variables {}",
            solver::sqp::Nlp::n(&p)
        );
        if let (Ok((p, st)), true) = (
            solver::to::setup(&task.scene, &model, &plan, targets, worst_ik, &settings),
            worst,
        ) {
            let (mut rows, _) = solver::sqp::Nlp::values(&p, &st).unwrap_or_default();
            rows.sort_by(|a, b| b.violation().total_cmp(&a.violation()));
            for r in rows.iter().take(8) {
                eprintln!(
                    "  warm start violates by {:.4}: {:?}",
                    r.violation(),
                    r.label
                );
            }
            eprintln!("  durations {:?}", st.t);
        }
    }
    // WORST=1 solves the problem directly instead of through `optimize`, and prints the rows
    // still violated at the end (no report: no drift, no `converged`, no trajectory).
    if worst
        && let Ok((p, st)) =
            solver::to::setup(&task.scene, &model, &plan, targets, worst_ik, &settings)
    {
        let out = solver::sqp::solve(&p, st, &settings.sqp);
        let (mut rows, _) = solver::sqp::Nlp::values(&p, &out.state).unwrap_or_default();
        rows.sort_by(|a, b| b.violation().total_cmp(&a.violation()));
        eprintln!(
            "  solved: {:?} after {} iterations",
            out.status, out.info.iterations
        );
        for r in rows.iter().take(12) {
            eprintln!("  end violates by {:.4}: {:?}", r.violation(), r.label);
        }
        eprintln!("  durations {:.2?}", out.state.t);
        return;
    }
    match solver::to::optimize(&task.scene, &model, &plan, targets, &ik, &settings) {
        Ok(r) => {
            report(&r);
            palm_turns(&task, &plan, &model, &r);
        }
        Err(e) => eprintln!("to: {e:?}"),
    }
}

/// The report's verdict and figures.
fn report(r: &solver::to::Report) {
    eprintln!(
        "to: converged {} from the {} start ({} attempts) status {:?} cost {:.4} residual {:.4} jerk {:.4} iterations {} max violation {:.2e} contact drift {:.4} m knots {} vars {} in {:.2} s, {} frames\n  durations {:.2?}\n  {}",
        r.converged,
        r.start.name(),
        r.attempts,
        r.status,
        r.cost,
        r.residual,
        r.jerk,
        r.iterations,
        r.max_violation,
        r.contact_drift,
        r.knots,
        r.variables,
        r.solve_time,
        r.trajectory.frames.len(),
        r.durations,
        r.feedback
    );
}

/// Over each run of 50 Hz frames in which a palm holds one contact, how far the palm turns
/// about its face normal and how far its point moves, both in the frame of what it touches:
/// a palm is a point contact, so nothing holds the turn.
fn palm_turns(task: &Task, plan: &ContactPlan, model: &robots::Model, r: &solver::to::Report) {
    let tr = &r.trajectory;
    let pose = |p: [f64; 3], q: [f64; 4]| {
        let rot = unit_quaternion_wxyz(q).to_rotation_matrix().into_inner();
        Se3::new(rot, Vec3::new(p[0], p[1], p[2]))
    };
    for (c, ch) in task.scene.channels.iter().enumerate() {
        let Some(frame) = model.contact_for_channel(&ch.name) else {
            continue;
        };
        let body_name = &model.body_name[frame.body];
        let body = tr.body_names.iter().position(|n| n == body_name);
        let (ChannelKind::Ee, Some(body)) = (ch.kind, body) else {
            continue;
        };
        let value = |i: usize| plan.modes[tr.frames[i].mode].values[c];
        let mut i = 0;
        while i < tr.frames.len() {
            let mut j = i;
            while j + 1 < tr.frames.len() && value(j + 1) == value(i) {
                j += 1;
            }
            if let Some(f) = value(i).env_id().and_then(|e| task.scene.feature(e)) {
                let holder = &task.scene.objects[f.object].name;
                let slot = tr.object_names.iter().position(|n| n == holder);
                let local = |k: usize| {
                    let fr = &tr.frames[k];
                    let h = slot.map_or(Se3::IDENTITY, |s| {
                        pose(fr.object_pos[s], fr.object_quat_wxyz[s])
                    });
                    let b = pose(fr.body_pos[body], fr.body_quat_wxyz[body]);
                    h.inverse().compose(&frame.world_pose(&b))
                };
                let first = local(i);
                let (mut turn, mut moved) = (0.0f64, 0.0f64);
                for k in i..=j {
                    let p = local(k);
                    // With the normals (z) aligned, the relative rotation is one about z.
                    let rel = first.rot.transpose() * p.rot;
                    turn = turn.max(rel[(1, 0)].atan2(rel[(0, 0)]).abs());
                    moved = moved.max((p.trans - first.trans).norm());
                }
                eprintln!(
                    "  {} on {holder}, modes {} to {} ({} frames): turns {turn:.3} rad, its point moves {moved:.4} m",
                    ch.name,
                    tr.frames[i].mode,
                    tr.frames[j].mode,
                    j - i + 1
                );
            }
            i = j + 1;
        }
    }
}
