//! Scores and feedback (DESIGN.md section 7): one number per node, in bands that make any
//! progress visible, and text that always names the band and why the node stopped there.

use serde::{Deserialize, Serialize};

use scenes::program::ProgramError;
use scenes::rules::Violation;
use scenes::{ContactPlan, Task};

use crate::prompt::goal_line;

/// Where an evaluation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Band {
    /// The program did not run or did not return a plan (score 0).
    Program,
    /// The plan broke a static rule (score 0).
    Rules,
    /// Discrete goal progress k/N in [0, 1), or all matched with later stages not run.
    Goal,
    /// All goal channels match; 1 + K̂/K from the kinematic check.
    Ik,
    /// Kinematically feasible; the trajectory optimisation did not converge (score 2).
    To,
    /// Kinematically feasible and the TO converged: 2 + 1/(1 + J/J_ref).
    Valid,
}

impl Band {
    /// The band's name as printed.
    pub fn name(self) -> &'static str {
        match self {
            Band::Program => "program",
            Band::Rules => "rules",
            Band::Goal => "goal",
            Band::Ik => "ik",
            Band::To => "to",
            Band::Valid => "valid",
        }
    }
}

/// The outcome of evaluating one program on one task.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The score, in the bands of DESIGN.md section 7.
    pub score: f64,
    /// Where it stopped.
    pub band: Band,
    /// Matched / required goal channels (null when no plan was produced).
    pub goal_progress: Option<f64>,
    /// Text for the LLM: the band and why.
    pub feedback: String,
    /// The program's failure, when it had one.
    pub program_error: Option<ProgramError>,
    /// Broken static rules.
    pub violations: Vec<Violation>,
    /// The expanded plan, when the program produced one.
    #[serde(skip)]
    pub plan: Option<ContactPlan>,
}

/// Most rule violations spelled out in feedback (the rest are counted).
const MAX_LISTED: usize = 8;

/// Scores a program run up to the rules stage.
pub fn score_rules(task: &Task, run: Result<ContactPlan, ProgramError>) -> Evaluation {
    let plan = match run {
        Err(e) => {
            return Evaluation {
                score: 0.0,
                band: Band::Program,
                goal_progress: None,
                feedback: format!("band program (score 0): the program failed: {e}"),
                program_error: Some(e),
                violations: vec![],
                plan: None,
            };
        }
        Ok(p) => p,
    };
    let scene = &task.scene;
    let violations = scenes::rules::check(scene, &plan);
    if !violations.is_empty() {
        let mut fb = format!(
            "band rules (score 0): the plan ({} modes) breaks {} static rule{}:",
            plan.len(),
            violations.len(),
            if violations.len() == 1 { "" } else { "s" }
        );
        for v in violations.iter().take(MAX_LISTED) {
            let src = plan
                .sources
                .get(v.mode)
                .map(|s| format!(" [{}]", s.describe()))
                .unwrap_or_default();
            fb.push_str(&format!("\n- rule {}: {v}{src}", v.rule));
        }
        if violations.len() > MAX_LISTED {
            fb.push_str(&format!(
                "\n- ... and {} more",
                violations.len() - MAX_LISTED
            ));
        }
        return Evaluation {
            score: 0.0,
            band: Band::Rules,
            goal_progress: None,
            feedback: fb,
            program_error: None,
            violations,
            plan: Some(plan),
        };
    }
    let goal = task.goal();
    let last = plan
        .modes
        .last()
        .cloned()
        .unwrap_or_else(|| scene.initial_mode());
    let (k, n) = goal.progress(&last);
    let progress = k as f64 / n as f64;
    if k < n {
        let mut fb = format!(
            "band goal (score {progress:.2}): {k} of {n} required channels match in the final mode (mode {}):",
            plan.len() - 1
        );
        for g in &goal.discrete {
            let have = last.values[g.channel];
            if have != g.value {
                let name = &scene.channels[g.channel].name;
                fb.push_str(&format!(
                    "\n- {}, but it is {have}",
                    goal_line(name, &g.value)
                ));
            }
        }
        fb.push_str("\nThe kinematic check runs once every goal channel matches.");
        return Evaluation {
            score: progress,
            band: Band::Goal,
            goal_progress: Some(progress),
            feedback: fb,
            program_error: None,
            violations,
            plan: Some(plan),
        };
    }
    Evaluation {
        score: 1.0,
        band: Band::Goal,
        goal_progress: Some(1.0),
        feedback: format!(
            "band goal (score 1.00): all {n} required channels match in the final mode of {} modes; the kinematic check was not run (stage rules)",
            plan.len()
        ),
        program_error: None,
        violations,
        plan: Some(plan),
    }
}

/// Runs the kinematic check on an evaluation that reached the goal (all channels matched) and
/// scores it in the ik band: `1 + K̂/K`, 2 when the whole plan is feasible. With `upto` K, it
/// checks modes 0..K only and runs on any plan that passed the static rules (no goal gate).
/// Evaluations that stopped earlier are returned unchanged, with no report.
pub fn score_ik(
    task: &Task,
    model: &robots::Model,
    ev: Evaluation,
    settings: &solver::ik::Settings,
    upto: Option<usize>,
) -> (Evaluation, Option<solver::ik::Report>) {
    let reached = ev.band == Band::Goal && (upto.is_some() || ev.goal_progress == Some(1.0));
    let Some(plan) = ev.plan.as_ref().filter(|_| reached) else {
        return (ev, None);
    };
    let report = match upto {
        Some(k) => solver::ik::check_upto(&task.scene, model, plan, k, settings),
        None => solver::ik::check(&task.scene, model, plan, settings),
    };
    let score = 1.0 + report.prefix as f64 / report.modes.max(1) as f64;
    let feedback = if report.feasible {
        format!(
            "band ik (score {score:.2}): {} The trajectory optimisation was not run (stage ik).",
            report.feedback
        )
    } else {
        let src = source_note(plan, report.failed_mode);
        format!("band ik (score {score:.2}): {}{src}", report.feedback)
    };
    (
        Evaluation {
            score,
            band: Band::Ik,
            feedback,
            ..ev
        },
        Some(report),
    )
}

/// " (mode M comes from walk at line L)": the program line behind a failing mode, so that
/// feedback points a repair at the line to change.
fn source_note(plan: &ContactPlan, mode: Option<usize>) -> String {
    mode.and_then(|m| Some((m, plan.sources.get(m)?)))
        .map(|(m, s)| format!(" (mode {m} comes from {})", s.describe()))
        .unwrap_or_default()
}

/// J_ref of DESIGN.md section 7: the TO cost that scores 2.5.
pub const J_REF: f64 = 10.0;

/// Runs the TO on an evaluation the kinematic check found feasible and scores it: 2 when the
/// TO does not converge, else `2 + 1/(1 + J/J_ref)` (band valid). Evaluations that stopped
/// earlier are returned unchanged, with no report.
pub fn score_to(
    task: &Task,
    model: &robots::Model,
    ev: Evaluation,
    ik: &solver::ik::Report,
    settings: &solver::to::Settings,
) -> (Evaluation, Option<solver::to::Report>) {
    let Some(plan) = ev.plan.as_ref().filter(|_| ik.feasible) else {
        return (ev, None);
    };
    let report =
        match solver::to::optimize(&task.scene, model, plan, &task.goal().targets, ik, settings) {
            Ok(r) => r,
            Err(e) => {
                let feedback = format!(
                    "band to (score 2.00): {} The trajectory optimisation could not start ({e:?}).",
                    ik.feedback
                );
                return (
                    Evaluation {
                        score: 2.0,
                        band: Band::To,
                        feedback,
                        ..ev
                    },
                    None,
                );
            }
        };
    let (score, band) = if report.converged {
        (2.0 + 1.0 / (1.0 + report.cost / J_REF), Band::Valid)
    } else {
        (2.0, Band::To)
    };
    let src = source_note(plan, report.failed_mode);
    let feedback = format!(
        "band {} (score {score:.3}): {} {}{src}",
        band.name(),
        ik.feedback,
        report.feedback
    );
    (
        Evaluation {
            score,
            band,
            feedback,
            ..ev
        },
        Some(report),
    )
}

/// The `to` object of `check --json` (DESIGN.md section 12).
pub fn to_json(report: &solver::to::Report) -> serde_json::Value {
    serde_json::json!({
        "converged": report.converged,
        "status": format!("{:?}", report.status),
        "cost": report.cost,
        "residual": report.residual,
        "jerk": report.jerk,
        "iterations": report.iterations,
        "start": report.start.name(),
        "attempts": report.attempts,
        "max_violation": report.max_violation,
        "contact_drift": report.contact_drift,
        "worst": report.worst,
        "durations": report.durations,
        "duration": report.durations.iter().sum::<f64>(),
        "knots": report.knots,
        "variables": report.variables,
        "frames": report.trajectory.frames.len(),
        "fps": report.trajectory.fps,
        "feedback": report.feedback,
    })
}

/// The `ik` object of `check --json` (DESIGN.md section 12).
pub fn ik_json(report: &solver::ik::Report) -> serde_json::Value {
    let cause = report.cause.as_ref().map(|c| {
        serde_json::json!({
            "channel": c.channel,
            "feature": c.feature,
            "constraint": c.constraint,
            "bodies": c.bodies.as_ref().map(|(a, b)| [a, b]),
            "amount": c.amount,
            "at_joint_limits": c.at_limits,
            "text": c.text,
            "transition": report.failed_transition,
        })
    });
    serde_json::json!({
        "feasible": report.feasible,
        "prefix": report.prefix,
        "modes": report.modes,
        "failed_mode": report.failed_mode,
        "cause": cause,
        "feedback": report.feedback,
        "iterations": report.iterations,
        "factorisations": report.factorisations,
        "solves": report.solves,
        "knots": report.knots.len(),
    })
}

/// The per-knot output of the kinematic check (the TO's warm start) as JSON: for each knot
/// its mode, whether it is the switch into that mode, the robot configuration in the form
/// `robot fk --q` reads, and the pose of every movable object. When the plan is infeasible
/// these are the knots of the longest feasible prefix.
pub fn knots_json(model: &robots::Model, report: &solver::ik::Report) -> serde_json::Value {
    let knots: Vec<serde_json::Value> = report
        .knots
        .iter()
        .map(|k| {
            let joint_pos: serde_json::Map<String, serde_json::Value> = (0..model.njoints())
                .map(|j| (model.joint_names[j].clone(), k.q[model.idx_q(j)].into()))
                .collect();
            let objects: serde_json::Map<String, serde_json::Value> = k
                .objects
                .iter()
                .map(|(name, p)| {
                    (
                        name.clone(),
                        serde_json::json!({ "xyz": [p[0], p[1], p[2]], "yaw": p[3] }),
                    )
                })
                .collect();
            serde_json::json!({
                "mode": k.mode,
                "switch": k.switch,
                "config": {
                    "base_pos": &k.q[0..3],
                    "base_quat_wxyz": &k.q[3..7],
                    "joint_pos": joint_pos,
                },
                "objects": objects,
            })
        })
        .collect();
    serde_json::json!({
        "feasible": report.feasible,
        "prefix": report.prefix,
        "modes": report.modes,
        "knots": knots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::program::{Limits, evaluate};
    use scenes::{SceneLibrary, TaskId};

    #[test]
    fn a_to_that_stops_short_names_the_mode_and_the_line_it_comes_from() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/scenes");
        let lib = SceneLibrary::with_dirs(&[dir]).expect("fixture scenes");
        let id = TaskId::parse("step_forward/default/stand_forward").expect("id");
        let task = lib.task(&id).expect("task");
        // The program's walk is on line 4; every mode after the first comes from it.
        let src = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/plans/step_forward.py"
        ))
        .expect("fixture plan");
        let model = robots::g1::model();
        let ev = score_rules(
            &task,
            evaluate(&task.scene, &src, &Limits::default()).map(|(p, _)| p),
        );
        let (ev, ik) = score_ik(&task, &model, ev, &solver::ik::Settings::default(), None);
        let ik = ik.expect("the check ran");
        assert!(ik.feasible, "{}", ev.feedback);
        // One SQP iteration leaves the rows violated.
        let mut settings = solver::to::Settings::default();
        settings.sqp.max_iter = 1;
        let (ev, to) = score_to(&task, &model, ev, &ik, &settings);
        let to = to.expect("the TO ran");
        assert!(!to.converged);
        let m = to.failed_mode.expect("a mode blamed");
        assert!(m >= 1, "{m}");
        assert!(
            ev.feedback
                .contains(&format!("(mode {m} comes from walk(plan, 2) at line 4")),
            "{}",
            ev.feedback
        );
        assert!(
            ev.feedback.contains(&format!("in mode {m}, violated by")),
            "{}",
            ev.feedback
        );
    }
}
