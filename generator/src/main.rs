//! `motiondisco`: discover humanoid loco-manipulation motions and write them as datasets.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;

use generator::driver::{self, DriverError};
use generator::evaluate::{Evaluator, Runner, Stage};
use generator::{prompt, search};
use scenes::program::isolate::{Worker, serve};
use scenes::program::{ErrorKind, ProgramError};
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
        /// With `--stage ik`: check modes 0..K only, whether or not the plan reaches the goal
        /// (the later modes still guide where a walk heads).
        #[arg(long, value_name = "K")]
        upto: Option<usize>,
    },
    /// Search for plans of a task: LLM-guided evolution of plan programs.
    Search {
        /// scene/variation/goal
        task: String,
        #[command(flatten)]
        search: SearchArgs,
        /// Keep the search state and the tree (meta/nodes/*.parquet) in this directory.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Continue the search saved under --out.
        #[arg(long)]
        resume: bool,
        /// Print one JSON summary on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The paper's Table 1: single call (SC), search without text feedback (MD w/o TF) and
    /// with it (MD), on every benchmark task.
    Ablate {
        #[command(flatten)]
        search: SearchArgs,
        /// Only these tasks (default: the eight benchmark tasks).
        #[arg(long = "task", value_name = "TASK")]
        tasks: Vec<String>,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Run a sweep of searches over tasks, variations and seeds and write every distinct
    /// valid trajectory to a dataset (LeRobot v3 layout).
    Generate {
        /// The sweep: [sweep] tasks, variations, seeds; [search] backend, budget, options;
        /// [output] fps.
        #[arg(long, value_name = "SWEEP.toml")]
        config: PathBuf,
        /// The dataset directory.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Finish a sweep interrupted in --out.
        #[arg(long)]
        resume: bool,
        /// Run shard I of N (default: from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT).
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Print one JSON summary on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Export a dataset's episodes for motion-tracking pipelines.
    Export {
        /// The dataset directory.
        dir: PathBuf,
        /// beyondmimic | mjlab | lafan-csv
        #[arg(long, value_name = "FORMAT")]
        format: String,
        /// Where the files go.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Counts, valid share and diversity of a dataset, per task.
    Inspect {
        /// The dataset directory.
        dir: PathBuf,
        /// Also draw SVG plots here: feet and hands of every episode per task, best score
        /// against nodes per search.
        #[arg(long, value_name = "OUT")]
        plots: Option<PathBuf>,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Robot model tools.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
    /// Internal: evaluate one plan program from stdin (the sandbox worker).
    #[command(name = "__plan-worker", hide = true)]
    PlanWorker,
    /// Internal: load a plugin backend and answer its calls from stdin (the plugin host).
    #[command(name = "__plugin-host", hide = true)]
    PluginHost {
        /// The plugin library.
        lib: PathBuf,
    },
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

/// The options every search takes.
#[derive(clap::Args, Clone)]
struct SearchArgs {
    /// builtin | anthropic | openai | replay:FILE | record:FILE | plugin:LIB
    #[arg(long, value_name = "KIND")]
    backend: String,
    /// Evaluated nodes (roots excluded).
    #[arg(long, default_value_t = 40)]
    budget: usize,
    /// Drives every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Wall-time budget, seconds.
    #[arg(long, value_name = "SECONDS")]
    wall_time: Option<f64>,
    /// LLM cost ceiling, USD.
    #[arg(long, value_name = "USD")]
    max_cost: Option<f64>,
    /// The deepest stage each node is evaluated to.
    #[arg(long, value_enum, default_value_t = StageArg::Ik)]
    stage: StageArg,
    /// Evaluations at once (default: the cores). The tree does not depend on it.
    #[arg(long)]
    workers: Option<usize>,
    /// Proposals drawn per batch from one snapshot of the tree.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Islands.
    #[arg(long, default_value_t = 2)]
    islands: usize,
    /// Leave the feedback text out of prompts (the paper's "MD w/o TF").
    #[arg(long)]
    no_text_feedback: bool,
    /// Every proposal a single call from the root (the paper's "SC").
    #[arg(long)]
    single_call: bool,
    /// API base URL (OpenAI's includes /v1, Anthropic's does not).
    #[arg(long, value_name = "URL")]
    base_url: Option<String>,
    /// Model name.
    #[arg(long)]
    model: Option<String>,
    /// Embedding model (OpenAI format).
    #[arg(long)]
    embed_model: Option<String>,
    /// The backend `record:FILE` records.
    #[arg(long, value_name = "KIND")]
    record_backend: Option<String>,
    /// Per-request timeout of the HTTP backends, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 180.0)]
    timeout: f64,
    /// Retries of an HTTP request after 429, 5xx, 529 or a timeout.
    #[arg(long, default_value_t = 6)]
    max_retries: u32,
}

impl SearchArgs {
    fn options(
        &self,
        lib: &SceneLibrary,
        out: Option<PathBuf>,
        resume: bool,
        progress: bool,
    ) -> anyhow::Result<driver::SearchOptions> {
        let workers = self.workers.unwrap_or_else(|| {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            cores.min(generator::sweep::config::MAX_WORKERS)
        });
        generator::sweep::config::check_search_sizes(workers, self.batch, self.islands, |f| {
            format!("--{f}")
        })
        .map_err(bad)?;
        if self.wall_time.is_some_and(|w| w.is_nan() || w <= 0.0)
            || self.max_cost.is_some_and(|c| c.is_nan() || c < 0.0)
        {
            return Err(bad(
                "--wall-time must be positive and --max-cost not negative",
            ));
        }
        let settings = search::Settings {
            seed: self.seed,
            islands: self.islands,
            batch: self.batch,
            text_feedback: !self.no_text_feedback,
            single_call: self.single_call,
            ..search::Settings::default()
        };
        if self.timeout.is_nan() || self.timeout <= 0.0 {
            return Err(bad("--timeout must be positive"));
        }
        let backend_options = backend_options(
            lib,
            self.max_retries,
            self.timeout,
            &self.base_url,
            &self.model,
            &self.embed_model,
            &self.record_backend,
        );
        Ok(driver::SearchOptions {
            backend: self.backend.clone(),
            backend_options,
            settings,
            budget: search::Budget {
                nodes: self.budget,
                wall_s: self.wall_time,
                cost_usd: self.max_cost,
            },
            stage: self.stage.into(),
            workers,
            out,
            resume,
            progress,
            runner: Runner::Sandbox(worker()?),
            keep: None,
            fps: solver::to::FPS,
            multi: None,
            shared: None,
        })
    }
}

/// The backend options of a search (`search` flags or a sweep's `[search]`): HTTP retries and
/// timeout, endpoint and models, keys from the environment, scenes for the builtin backend.
fn backend_options(
    lib: &SceneLibrary,
    max_retries: u32,
    timeout_s: f64,
    base_url: &Option<String>,
    model: &Option<String>,
    embed_model: &Option<String>,
    record_backend: &Option<String>,
) -> backends::Options {
    backends::Options {
        retry: backends::http::RetrySettings {
            max_retries,
            timeout: std::time::Duration::from_secs_f64(timeout_s.min(1e6)),
            ..Default::default()
        },
        base_url: base_url.clone(),
        model: model.clone(),
        embed_model: embed_model.clone(),
        record_backend: record_backend.clone(),
        library: Some(lib.clone()),
        // A crashing plugin then costs one call, not the run.
        plugin_host: std::env::current_exe()
            .ok()
            .map(|program| backends::plugin::Host {
                program,
                args: vec!["__plugin-host".into()],
            }),
        ..backends::Options::default()
    }
    .with_env_keys()
}

impl From<StageArg> for Stage {
    fn from(s: StageArg) -> Stage {
        match s {
            StageArg::Rules => Stage::Rules,
            StageArg::Ik => Stage::Ik,
            StageArg::To => Stage::To,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum StageArg {
    /// Program, static rules and goal progress.
    Rules,
    /// ... and the kinematic feasibility check.
    Ik,
    /// ... and the trajectory optimisation.
    To,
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
    match &cli.command {
        Command::PlanWorker => return ExitCode::from(serve() as u8),
        Command::PluginHost { lib } => {
            return ExitCode::from(backends::plugin::serve(lib) as u8);
        }
        _ => {}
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
    // The sandbox refuses a program past its source cap with its own message, which names
    // the size; only one past 1024 times the cap (64 MiB) is refused here, unread.
    let cap = scenes::program::Limits::default().max_source_bytes as u64;
    let bytes = generator::fsutil::read_capped(path, cap.saturating_mul(1024)).map_err(bad)?;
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
    let evaluator = Evaluator::new(task.clone(), Stage::Rules, Runner::Sandbox(worker()?));
    Ok(evaluator.run(&src))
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
            upto,
        } => cmd_check(
            &task(&lib, &t)?,
            &program,
            stage,
            json,
            (knots.as_deref(), upto),
        ),
        Command::Search {
            task: t,
            search,
            out,
            resume,
            json,
        } => {
            let task = task(&lib, &t)?;
            let o = search.options(&lib, out, resume, true)?;
            cmd_search(&task, &o, json)
        }
        Command::Ablate {
            search,
            tasks,
            json,
        } => cmd_ablate(&lib, &search, &tasks, json),
        Command::Generate {
            config,
            out,
            resume,
            shard,
            json,
        } => cmd_generate(&cli.scenes, &config, out, resume, shard.as_deref(), json),
        Command::Export { dir, format, out } => {
            let f = datasets::export::Format::parse(&format).map_err(bad)?;
            let files = datasets::export::export(&dir, f, &out).map_err(bad)?;
            eprintln!("{} files written to {}", files.len(), out.display());
            Ok(())
        }
        Command::Inspect { dir, plots, json } => cmd_inspect(&dir, plots.as_deref(), json),
        Command::Robot {
            command: RobotCommand::Fk { q, robot, json },
        } => cmd_robot_fk(&q, robot.as_deref(), json),
        Command::PlanWorker | Command::PluginHost { .. } => {
            unreachable!("handled before the library loads")
        }
    }
}

fn cmd_generate(
    scene_dirs: &[PathBuf],
    config_path: &Path,
    out: PathBuf,
    resume: bool,
    shard: Option<&str>,
    json: bool,
) -> anyhow::Result<()> {
    use generator::sweep::{self, config::Config, units::Shard};
    let text =
        generator::fsutil::read_text_capped(config_path, generator::fsutil::MAX_CONFIG_BYTES)
            .map_err(bad)?;
    let config = Config::parse(&text, config_path).map_err(bad)?;
    let mut dirs = scene_dirs.to_vec();
    dirs.extend(config.sweep.scenes.iter().cloned());
    let lib = library(&dirs)?;
    let shard = match shard {
        Some(s) => Shard::parse(s).map_err(bad)?,
        None => Shard::from_env(|k| std::env::var(k).ok())
            .map_err(bad)?
            .unwrap_or(Shard::ALL),
    };
    let s = &config.search;
    let backend_options = backend_options(
        &lib,
        s.max_retries.unwrap_or(6),
        s.timeout.unwrap_or(180.0),
        &s.base_url,
        &s.model,
        &s.embed_model,
        &s.record_backend,
    );
    let o = sweep::SweepOptions {
        config,
        config_text: text,
        library: lib,
        backend_options,
        out,
        resume,
        shard,
        progress: true,
        runner: Runner::Sandbox(worker()?),
    };
    let r = sweep::run(&o).map_err(|e| match e {
        DriverError::BadInput(m) => bad(m),
        DriverError::Internal(m) => anyhow::anyhow!(m),
    })?;
    eprint!("{}", sweep::table(&r));
    if json {
        println!("{}", serde_json::to_string(&r)?);
    }
    Ok(())
}

fn cmd_inspect(dir: &Path, plots: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let r = generator::inspect::inspect(dir).map_err(bad)?;
    if let Some(out) = plots {
        let files = generator::plots::plots(dir, out).map_err(bad)?;
        eprintln!("{} plots written to {}", files.len(), out.display());
    }
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print!("{}", generator::inspect::table(&r));
    }
    Ok(())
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
    (knots, upto): (Option<&Path>, Option<usize>),
) -> anyhow::Result<()> {
    if knots.is_some() && stage == StageArg::Rules {
        return Err(bad(
            "--knots needs --stage ik or to: the knots are the kinematic check's solution",
        ));
    }
    if upto.is_some() && stage != StageArg::Ik {
        return Err(bad(
            "--upto needs --stage ik: it runs the kinematic check on modes 0..K (the TO needs the whole plan)",
        ));
    }
    let t0 = Instant::now();
    let src = read_program(path)?;
    let evaluator =
        Evaluator::new(task.clone(), stage.into(), Runner::Sandbox(worker()?)).upto(upto);
    let t_run = Instant::now();
    let run = src.and_then(|s| evaluator.run(&s));
    let program_time = t_run.elapsed();
    // K is checked against the plan the program built, before any solve.
    if let (Some(k), Ok(plan)) = (upto, &run)
        && k >= plan.len()
    {
        return Err(bad(format!(
            "--upto {k}: the plan has {} modes, so K must be 0..{} (mode 0 is the scene's initial state)",
            plan.len(),
            plan.len().saturating_sub(1)
        )));
    }
    let out = evaluator.evaluate_run(|| run);
    let (ev, ik, to, model) = (out.eval, out.ik, out.to, evaluator.model());
    let t = generator::evaluate::Timing {
        program: program_time,
        ..out.timing
    };
    if let Some(file) = knots {
        // No knots when the check never ran (the plan stopped at an earlier band): an empty
        // list says so rather than a missing file.
        let value = match (&ik, model) {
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
                "upto": upto,
                "score": ev.score,
                "band": ev.band.name(),
                "goal_progress": ev.goal_progress,
                "feedback": ev.feedback,
                "modes": ev.plan.as_ref().map(|p| p.len()),
                "program_error": ev.program_error,
                "violations": ev.violations,
                "ik": ik.as_ref().map(generator::scoring::ik_json),
                "to": to.as_ref().map(generator::scoring::to_json),
                "timing_ms": { "program": ms(t.program), "rules": ms(t.rules), "ik": t.ik.map(ms), "to": t.to.map(ms), "total": ms(t0.elapsed()) },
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

fn driver_error(e: DriverError) -> anyhow::Error {
    match e {
        DriverError::BadInput(m) => bad(m),
        DriverError::Internal(m) => anyhow::anyhow!(m),
    }
}

fn cmd_search(task: &Task, o: &driver::SearchOptions, json: bool) -> anyhow::Result<()> {
    let (_, s) = driver::run(task, o).map_err(driver_error)?;
    if json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        let secs = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1} s"));
        println!(
            "{}: {} nodes, {} valid ({:.1} %), {} kinematically feasible ({:.1} %)",
            s.task, s.nodes, s.valid, s.valid_pct, s.feasible, s.feasible_pct
        );
        println!(
            "best score {:.3} (node {}), best cost {}, first valid {}, first feasible {}",
            s.best_score,
            s.best_node.map_or("-".into(), |n| n.to_string()),
            s.best_cost.map_or("-".into(), |c| format!("{c:.2}")),
            secs(s.first_valid_s),
            secs(s.first_feasible_s)
        );
        println!(
            "{} LLM calls, {} tokens, ${:.4}, {:.1} s, stopped by {}",
            s.llm_calls,
            s.tokens,
            s.cost_usd,
            s.elapsed_s,
            s.stop
                .map_or("-".into(), |x| format!("{x:?}").to_lowercase())
        );
    }
    Ok(())
}

fn cmd_ablate(
    lib: &SceneLibrary,
    args: &SearchArgs,
    tasks: &[String],
    json: bool,
) -> anyhow::Result<()> {
    let ids: Vec<String> = if tasks.is_empty() {
        lib.default_tasks()
            .into_iter()
            .map(|t| t.to_string())
            .collect()
    } else {
        tasks.to_vec()
    };
    let mut rows = Vec::new();
    for id in &ids {
        let task = task(lib, id)?;
        // The three variants propose many of the same programs (the builtin's first child
        // is its template in all three): each is evaluated once and charged to each search.
        let shared = search::SharedEvaluations::default();
        let mut cells = Vec::new();
        for (name, single, feedback) in [
            ("SC", true, true),
            ("MD w/o TF", false, false),
            ("MD", false, true),
        ] {
            let mut a = args.clone();
            a.single_call = single;
            a.no_text_feedback = !feedback;
            // SC is one call: the paper's single-call baseline.
            if single {
                a.budget = 1;
            }
            let mut o = a.options(lib, None, false, !json)?;
            o.shared = Some(shared.clone());
            let (_, s) = driver::run(&task, &o).map_err(driver_error)?;
            eprintln!(
                "{id} {name}: {} nodes, valid {:.1} %, feasible {:.1} %, best score {:.3}, {:.1} s",
                s.nodes, s.valid_pct, s.feasible_pct, s.best_score, s.elapsed_s
            );
            cells.push((name, s));
        }
        rows.push((id.clone(), cells));
    }
    if json {
        let v: Vec<_> = rows
            .iter()
            .map(|(id, cells)| {
                let m: serde_json::Map<String, serde_json::Value> = cells
                    .iter()
                    .map(|(n, s)| (n.to_string(), serde_json::to_value(s).unwrap_or_default()))
                    .collect();
                json!({ "task": id, "runs": m })
            })
            .collect();
        println!(
            "{}",
            json!({ "budget": args.budget, "seed": args.seed, "tasks": v })
        );
        return Ok(());
    }
    let cost =
        |s: &search::report::Summary| s.best_cost.map_or("/".to_string(), |c| format!("{c:.2}"));
    let mins = |s: &search::report::Summary| {
        s.first_valid_s
            .map_or("/".to_string(), |t| format!("{:.2}", t / 60.0))
    };
    println!(
        "{:<52} {:>8} | {:>8} {:>7} {:>7} | {:>8} {:>7} {:>7} {:>9} {:>7}",
        "task",
        "SC cost",
        "cost",
        "valid%",
        "feas%",
        "cost",
        "valid%",
        "feas%",
        "time[min]",
        "best"
    );
    println!(
        "{:<52} {:>8} | {:^24} | {:^42}",
        "", "SC", "MD w/o TF", "MD"
    );
    for (id, c) in &rows {
        let (sc, wo, md) = (&c[0].1, &c[1].1, &c[2].1);
        println!(
            "{:<52} {:>8} | {:>8} {:>7.1} {:>7.1} | {:>8} {:>7.1} {:>7.1} {:>9} {:>7.3}",
            id,
            cost(sc),
            cost(wo),
            wo.valid_pct,
            wo.feasible_pct,
            cost(md),
            md.valid_pct,
            md.feasible_pct,
            mins(md),
            md.best_score
        );
    }
    Ok(())
}

/// Writes a file atomically; a path that cannot be written is bad input.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    generator::fsutil::write_atomic(path, bytes).map_err(bad)
}
