//! `motiondisco`: discover humanoid loco-manipulation motions and write them as datasets.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;

use generator::prompt;
use generator::scoring::{Evaluation, score_rules};
use scenes::program::isolate::{Worker, evaluate_isolated, serve};
use scenes::program::{ErrorKind, Limits, ProgramError};
use scenes::{ContactPlan, SceneLibrary, Task, TaskId};

#[derive(Parser)]
#[command(
    name = "motiondisco",
    version,
    about = "LLM-guided discovery of humanoid loco-manipulation motions"
)]
struct Cli {
    /// Extra directory of scene files (*.toml); may be repeated. Later scenes replace
    /// builtin ones of the same name.
    #[arg(long = "scenes", value_name = "DIR", global = true)]
    scenes: Vec<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the tasks (scene/variation/goal) of every scene.
    Tasks {
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Print the planner prompt of a task.
    Prompt {
        /// scene/variation/goal, e.g. parkour_pick_place_2/default/place_box_on_table
        task: String,
    },
    /// Run a plan program and print the expanded contact-mode sequence.
    Plan {
        /// scene/variation/goal
        task: String,
        /// A file holding generate_contact_plan(scene) or only its body.
        program: PathBuf,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Score a plan program: program, static rules, goal progress.
    Check {
        /// scene/variation/goal
        task: String,
        /// A file holding generate_contact_plan(scene) or only its body.
        program: PathBuf,
        /// The deepest stage to run.
        #[arg(long, value_enum, default_value_t = StageArg::Rules)]
        stage: StageArg,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// With `--stage ik`: write the solved knots (mode, configuration, object poses)
        /// to this JSON file; each knot's `config` is a `robot fk --q` file.
        #[arg(long, value_name = "FILE.json")]
        knots: Option<PathBuf>,
    },
    /// Robot model tools.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
    /// Internal: evaluate one plan program from stdin (the sandbox worker).
    #[command(name = "__plan-worker", hide = true)]
    PlanWorker,
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Print the world pose of every link for a configuration.
    Fk {
        /// JSON file: {"base_pos": [x, y, z], "base_quat_wxyz": [w, x, y, z], "joint_pos": {name: rad}}.
        /// The base defaults to the origin, unlisted joints to 0.
        #[arg(long = "q", value_name = "FILE.json")]
        q: PathBuf,
        /// Another robot: a URDF (with <stem>.toml beside it when present) or a side file.
        /// Defaults to the built-in Unitree G1.
        #[arg(long, value_name = "FILE")]
        robot: Option<PathBuf>,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum StageArg {
    /// Program, static rules and goal progress.
    Rules,
    /// ... and the kinematic feasibility check.
    Ik,
}

/// Bad input: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

fn bad(msg: impl Into<String>) -> anyhow::Error {
    BadInput(msg.into()).into()
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    if let Command::PlanWorker = cli.command {
        return ExitCode::from(serve() as u8);
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("motiondisco: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

fn library(dirs: &[PathBuf]) -> anyhow::Result<SceneLibrary> {
    SceneLibrary::with_dirs(dirs).map_err(|e| bad(e.to_string()))
}

fn task(lib: &SceneLibrary, id: &str) -> anyhow::Result<Task> {
    let id = TaskId::parse(id).map_err(bad)?;
    lib.task(&id).map_err(|e| bad(e.to_string()))
}

fn worker() -> anyhow::Result<Worker> {
    Ok(Worker {
        program: std::env::current_exe()
            .context("cannot locate the motiondisco executable for the plan sandbox")?,
        args: vec!["__plan-worker".into()],
    })
}

/// Reads a program file; unreadable files are bad input, undecodable text is a program error.
fn read_program(path: &Path) -> anyhow::Result<Result<String, ProgramError>> {
    let bytes = std::fs::read(path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    Ok(String::from_utf8(bytes).map_err(|e| ProgramError {
        kind: ErrorKind::Syntax,
        line: None,
        column: None,
        message: format!(
            "the program is not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    }))
}

fn run_program(task: &Task, path: &Path) -> anyhow::Result<Result<ContactPlan, ProgramError>> {
    let src = match read_program(path)? {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    let w = worker()?;
    Ok(evaluate_isolated(&w, &task.scene, &src, &Limits::default()).map(|(p, _)| p))
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let lib = library(&cli.scenes)?;
    match cli.command {
        Command::Tasks { json } => cmd_tasks(&lib, json),
        Command::Prompt { task: t } => {
            print!("{}", prompt::render(&task(&lib, &t)?));
            Ok(())
        }
        Command::Plan {
            task: t,
            program,
            json,
        } => cmd_plan(&task(&lib, &t)?, &program, json),
        Command::Check {
            task: t,
            program,
            stage,
            json,
            knots,
        } => cmd_check(&task(&lib, &t)?, &program, stage, json, knots.as_deref()),
        Command::Robot {
            command: RobotCommand::Fk { q, robot, json },
        } => cmd_robot_fk(&q, robot.as_deref(), json),
        Command::PlanWorker => unreachable!("handled before the library loads"),
    }
}

fn cmd_robot_fk(q_path: &Path, robot: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let model = match robot {
        Some(path) => robots::from_path(path).map_err(|e| bad(e.to_string()))?,
        None => robots::g1::model(),
    };
    for w in &model.warnings {
        eprintln!("motiondisco: note: {w}");
    }
    let text =
        std::fs::read_to_string(q_path).map_err(|e| bad(format!("{}: {e}", q_path.display())))?;
    let config = generator::robot_fk::parse_configuration(&model, &text)
        .map_err(|e| bad(format!("{}: {e}", q_path.display())))?;
    for n in &config.notes {
        eprintln!("motiondisco: note: {n}");
    }
    if json {
        println!("{}", generator::robot_fk::report_json(&model, &config.q));
    } else {
        print!("{}", generator::robot_fk::report_text(&model, &config.q));
    }
    Ok(())
}

fn cmd_tasks(lib: &SceneLibrary, json: bool) -> anyhow::Result<()> {
    let tasks: Vec<_> = lib.default_task_goals().collect();
    if json {
        let list: Vec<_> = tasks
            .iter()
            .map(|(id, s, g)| {
                json!({
                    "id": id.to_string(),
                    "scene": id.scene,
                    "variation": id.variation,
                    "goal": id.goal,
                    "text": g.text,
                    "channels": s.channels.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
                    "features": s.features.len(),
                    "source": s.source,
                })
            })
            .collect();
        println!(
            "{}",
            json!({ "tasks": list, "variations": "default, mirror, v<N> (N >= 1, seeded jitter)" })
        );
    } else {
        for (id, _, g) in &tasks {
            println!("{:<52} {}", id.to_string(), g.text);
        }
        eprintln!(
            "{} tasks; variations: default, mirror, v<N> (seeded jitter), e.g. banana/v3/grasp_banana",
            tasks.len()
        );
    }
    Ok(())
}

fn cmd_plan(task: &Task, path: &Path, json: bool) -> anyhow::Result<()> {
    let plan = run_program(task, path)?.map_err(|e| bad(format!("{}: {e}", path.display())))?;
    if json {
        let sources: Vec<_> = plan
            .sources
            .iter()
            .map(|s| serde_json::to_value(s).unwrap_or_default())
            .collect();
        println!(
            "{}",
            json!({
                "task": task.id.to_string(),
                "channels": plan.channels,
                "modes": plan.len(),
                "contact_mode_seq": plan.to_json(),
                "sources": sources,
            })
        );
        return Ok(());
    }
    let w: Vec<usize> = plan.channels.iter().map(|c| c.len().max(9)).collect();
    let mut head = format!("{:>5}", "mode");
    for (c, width) in plan.channels.iter().zip(&w) {
        head += &format!("  {c:<width$}");
    }
    println!("{head}  source");
    for (i, (m, src)) in plan.modes.iter().zip(&plan.sources).enumerate() {
        let mut line = format!("{i:>5}");
        for (v, width) in m.values.iter().zip(&w) {
            line += &format!("  {:<width$}", v.to_string());
        }
        println!("{line}  {}", src.describe());
    }
    Ok(())
}

fn cmd_check(
    task: &Task,
    path: &Path,
    stage: StageArg,
    json: bool,
    knots: Option<&Path>,
) -> anyhow::Result<()> {
    if knots.is_some() && stage != StageArg::Ik {
        return Err(bad(
            "--knots needs --stage ik: the knots are the kinematic check's solution",
        ));
    }
    let t0 = Instant::now();
    let run = run_program(task, path)?;
    let t_program = t0.elapsed();
    let t1 = Instant::now();
    let ev: Evaluation = score_rules(task, run);
    let t_rules = t1.elapsed();
    let t2 = Instant::now();
    // The model only for the stages that use it.
    let model = (stage == StageArg::Ik).then(robots::g1::model);
    let (ev, ik) = match &model {
        Some(m) => generator::scoring::score_ik(task, m, ev, &solver::ik::Settings::default()),
        None => (ev, None),
    };
    let t_ik = ik.as_ref().map(|_| t2.elapsed());
    if let Some(file) = knots {
        // No knots when the check never ran (the plan stopped at an earlier band): an empty
        // list says so rather than a missing file.
        let value = match (&ik, &model) {
            (Some(report), Some(m)) => generator::scoring::knots_json(m, report),
            _ => json!({ "feasible": null, "knots": [] }),
        };
        write_atomic(file, format!("{value:#}\n").as_bytes())?;
    }
    if json {
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        println!(
            "{}",
            json!({
                "task": task.id.to_string(),
                "score": ev.score,
                "band": ev.band.name(),
                "goal_progress": ev.goal_progress,
                "feedback": ev.feedback,
                "modes": ev.plan.as_ref().map(|p| p.len()),
                "program_error": ev.program_error,
                "violations": ev.violations,
                "ik": ik.as_ref().map(generator::scoring::ik_json),
                "to": null,
                "timing_ms": { "program": ms(t_program), "rules": ms(t_rules), "ik": t_ik.map(ms), "total": ms(t0.elapsed()) },
            })
        );
    } else {
        println!(
            "{}: score {:.3} (band {})",
            task.id,
            ev.score,
            ev.band.name()
        );
        println!("{}", ev.feedback);
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file beside it and a rename, so a reader never
/// sees a half-written file. A path that cannot be written is bad input.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let Some(name) = name else {
        return Err(bad(format!("{}: not a file path", path.display())));
    };
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            bad(format!("{}: cannot write: {e}", path.display()))
        })
}
