//! One program through the stages: run it (sandboxed), check the static rules and the goal,
//! then the kinematic check, then the trajectory optimisation. Shared by `check` and the
//! search.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use scenes::program::isolate::{Worker, evaluate_isolated};
use scenes::program::{Limits, ProgramError, evaluate};
use scenes::{ContactPlan, Task};

use crate::scoring::{Evaluation, score_ik, score_rules, score_to};

/// The deepest stage an evaluation runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Program, static rules and goal progress.
    Rules,
    /// ... and the kinematic feasibility check.
    Ik,
    /// ... and the trajectory optimisation.
    To,
}

/// Where plan programs run.
#[derive(Clone, Debug)]
pub enum Runner {
    /// In a worker process (LLM text: a program that overflows the stack or exhausts memory
    /// takes down the worker, not the search).
    Sandbox(Worker),
    /// In this process, on a thread with a big stack. Only for trusted programs (tests).
    InProcess,
}

/// Wall time of each stage.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timing {
    /// Running the program.
    pub program: Duration,
    /// Static rules and goal.
    pub rules: Duration,
    /// The kinematic check, when it ran.
    pub ik: Option<Duration>,
    /// The trajectory optimisation, when it ran.
    pub to: Option<Duration>,
}

/// What one evaluation found.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Score, band, feedback and the plan.
    pub eval: Evaluation,
    /// The kinematic check's report, when it ran.
    pub ik: Option<solver::ik::Report>,
    /// The trajectory optimisation's report, when it ran.
    pub to: Option<solver::to::Report>,
    /// Stage timings.
    pub timing: Timing,
}

/// Outcomes of valid programs, by program text: what the dataset writes, kept so that a valid
/// node's trajectory is not optimised twice.
pub type Kept = Arc<Mutex<HashMap<String, Outcome>>>;

/// Evaluates programs of one task up to a stage.
pub struct Evaluator {
    task: Task,
    stage: Stage,
    runner: Runner,
    limits: Limits,
    model: Option<robots::Model>,
    ik: solver::ik::Settings,
    to: solver::to::Settings,
    keep: Option<Kept>,
    /// Check modes 0..=K only, without the goal gate and without the TO.
    upto: Option<usize>,
}

/// Stack of the in-process evaluation thread (the parser recurses with nesting).
const STACK_BYTES: usize = 64 << 20;

impl Evaluator {
    /// An evaluator of `task` up to `stage`, running programs with `runner`.
    pub fn new(task: Task, stage: Stage, runner: Runner) -> Self {
        // The model only for the stages that use it.
        let model = (stage != Stage::Rules).then(robots::g1::model);
        Evaluator {
            task,
            stage,
            runner,
            limits: Limits::default(),
            model,
            ik: solver::ik::Settings::default(),
            to: solver::to::Settings::default(),
            keep: None,
            upto: None,
        }
    }

    /// Keeps the outcome of every valid program in `keep`.
    pub fn keeping(mut self, keep: Kept) -> Self {
        self.keep = Some(keep);
        self
    }

    /// Checks modes 0..=K only (`check --upto K`): the kinematic check runs whether or not the
    /// plan reaches the goal, and the TO does not run.
    pub fn upto(mut self, upto: Option<usize>) -> Self {
        self.upto = upto;
        self
    }

    /// Resamples trajectories at `fps` (default [`solver::to::FPS`]).
    pub fn with_fps(mut self, fps: f64) -> Self {
        self.to.fps = fps;
        self
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The stage it stops after.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The robot model, when the stage needs one.
    pub fn model(&self) -> Option<&robots::Model> {
        self.model.as_ref()
    }

    /// Runs the program alone.
    pub fn run(&self, src: &str) -> Result<ContactPlan, ProgramError> {
        match &self.runner {
            Runner::Sandbox(w) => {
                evaluate_isolated(w, &self.task.scene, src, &self.limits).map(|(p, _)| p)
            }
            Runner::InProcess => {
                let (scene, limits, src) = (&self.task.scene, &self.limits, src);
                std::thread::scope(|s| {
                    std::thread::Builder::new()
                        .stack_size(STACK_BYTES)
                        .spawn_scoped(s, || evaluate(scene, src, limits).map(|(p, _)| p))
                        .map_err(|e| internal(format!("cannot start the evaluation thread: {e}")))
                        .and_then(|h| {
                            h.join().unwrap_or_else(|_| {
                                Err(internal("the program's evaluation panicked".into()))
                            })
                        })
                })
            }
        }
    }

    /// Scores a program through every stage up to the evaluator's.
    pub fn evaluate(&self, src: &str) -> Outcome {
        let o = self.evaluate_run(|| self.run(src));
        if let Some(k) = &self.keep
            && o.eval.band == crate::scoring::Band::Valid
        {
            k.lock()
                .unwrap_or_else(|e| e.into_inner())
                .insert(src.to_string(), o.clone());
        }
        o
    }

    /// Scores the result of a program run (`run` is timed as the program stage).
    pub fn evaluate_run(&self, run: impl FnOnce() -> Result<ContactPlan, ProgramError>) -> Outcome {
        let t0 = Instant::now();
        let run = run();
        let program = t0.elapsed();
        let t1 = Instant::now();
        let eval = score_rules(&self.task, run);
        let rules = t1.elapsed();
        let t2 = Instant::now();
        let (eval, ik) = match &self.model {
            Some(m) => score_ik(&self.task, m, eval, &self.ik, self.upto),
            None => (eval, None),
        };
        let ik_time = ik.as_ref().map(|_| t2.elapsed());
        let t3 = Instant::now();
        let (eval, to) = match (&self.model, &ik) {
            (Some(m), Some(r)) if self.stage == Stage::To && self.upto.is_none() => {
                score_to(&self.task, m, eval, r, &self.to)
            }
            _ => (eval, None),
        };
        let to_time = to.as_ref().map(|_| t3.elapsed());
        Outcome {
            eval,
            ik,
            to,
            timing: Timing {
                program,
                rules,
                ik: ik_time,
                to: to_time,
            },
        }
    }
}

fn internal(message: String) -> ProgramError {
    ProgramError {
        kind: scenes::program::ErrorKind::Internal,
        line: None,
        column: None,
        message,
    }
}
