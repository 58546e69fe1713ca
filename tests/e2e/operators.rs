//! Careless operators and hostile input through the binary (issue 50): two runs on one output,
//! inputs edited between a kill and `--resume`, a resume with other flags, sweep sizes past
//! their caps, over-large scenes, and generated programs in the real sandbox.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use generator::fsutil::{lock, lock_path};
use generator::search::report::search_id;

const STEP: &str = "step_forward/default/stand_forward";

fn fixture_scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/scenes/step_forward.toml")
}

/// A fresh directory holding `scenes/step_forward.toml`, a copy of the fixture.
fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("md-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("scenes")).expect("dir");
    std::fs::copy(fixture_scene(), d.join("scenes/step_forward.toml")).expect("copy");
    d
}

/// The fixture's floor made 10 cm longer: another geometry under the same name.
fn edit_scene(d: &Path) {
    let f = d.join("scenes/step_forward.toml");
    let text = std::fs::read_to_string(&f).expect("read");
    assert!(text.contains("size = [1.5, 1.0]"));
    std::fs::write(&f, text.replace("size = [1.5, 1.0]", "size = [1.6, 1.0]")).expect("write");
}

fn restore_scene(d: &Path) {
    std::fs::copy(fixture_scene(), d.join("scenes/step_forward.toml")).expect("copy");
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn expect_exit(o: &Output, code: i32, what: &str) {
    assert_eq!(o.status.code(), Some(code), "{what}: {}", stderr(o));
}

/// `search STEP` of one node at `stage` with `backend`, on the scenes and output of `d`.
fn search(d: &Path, backend: &str, stage: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(["search", STEP, "--backend", backend, "--stage", stage])
        .args(["--budget", "1", "--workers", "1", "--scenes"])
        .arg(d.join("scenes"))
        .arg("--out")
        .arg(d.join("out"))
        .args(extra)
        .output()
        .expect("motiondisco runs")
}

#[test]
fn a_search_resumed_with_another_stage_backend_or_scene_or_while_running_is_refused() {
    let d = workdir("search");
    expect_exit(&search(&d, "builtin", "rules", &[]), 0, "the first run");
    // Item 9: another --stage, another --backend.
    let o = search(&d, "builtin", "ik", &["--resume"]);
    expect_exit(&o, 2, "another stage");
    assert!(
        stderr(&o).contains("--stage rules, this one ik"),
        "{}",
        stderr(&o)
    );
    let rec = format!("record:{}", d.join("r.jsonl").display());
    let o = search(
        &d,
        &rec,
        "rules",
        &["--resume", "--record-backend", "builtin"],
    );
    expect_exit(&o, 2, "another backend");
    assert!(
        stderr(&o).contains(&format!("--backend builtin, this one {rec}")),
        "{}",
        stderr(&o)
    );
    // Item 7: the scene file edited between runs.
    edit_scene(&d);
    let o = search(&d, "builtin", "rules", &["--resume"]);
    expect_exit(&o, 2, "an edited scene");
    assert!(
        stderr(&o).contains(&format!("the scene of {STEP} changed")),
        "{}",
        stderr(&o)
    );
    restore_scene(&d);
    // Item 6: a second run while the first holds the search.
    let id = search_id(STEP, 0);
    let held = lock(
        &lock_path(&d.join("out"), &format!("search-{id}")),
        "the test's holder",
    )
    .expect("the lock is free");
    let o = search(&d, "builtin", "rules", &["--resume"]);
    expect_exit(&o, 2, "a held search");
    let pid = format!("pid {}", std::process::id());
    assert!(
        stderr(&o).contains("the test's holder") && stderr(&o).contains(&pid),
        "{}",
        stderr(&o)
    );
    drop(held);
    expect_exit(
        &search(&d, "builtin", "rules", &["--resume"]),
        0,
        "resumed as it began",
    );
    let _ = std::fs::remove_dir_all(d);
}

/// `generate` of the sweep `text` (written to `d/SWEEP.toml`) into `d/out`.
fn generate(d: &Path, text: &str, extra: &[&str]) -> Output {
    let cfg = d.join("SWEEP.toml");
    std::fs::write(&cfg, text).expect("write");
    Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(["generate", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(d.join("out"))
        .args(extra)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .output()
        .expect("motiondisco runs")
}

/// One unit of one node at the rules stage: a sweep that takes a second.
const QUICK: &str = "[sweep]\ntasks = [\"step_forward/*\"]\nscenes = [\"scenes\"]\njobs = 1\n[search]\nbackend = \"builtin\"\nstage = \"rules\"\nbudget = 1\n";

#[test]
fn a_sweep_resumed_over_edited_scenes_or_while_running_is_refused() {
    let d = workdir("generate");
    expect_exit(&generate(&d, QUICK, &[]), 0, "the first run");
    // Item 7: the scene edited after the sweep began; its file and name are said.
    edit_scene(&d);
    let o = generate(&d, QUICK, &["--resume"]);
    expect_exit(&o, 2, "an edited scene");
    let file = d.join("scenes").join("step_forward.toml");
    assert!(
        stderr(&o).contains("scene 'step_forward'")
            && stderr(&o).contains(&file.display().to_string()),
        "{}",
        stderr(&o)
    );
    restore_scene(&d);
    // And a changed configuration names the key that changed.
    let o = generate(
        &d,
        &QUICK.replace("budget = 1", "budget = 2"),
        &["--resume"],
    );
    expect_exit(&o, 2, "another configuration");
    assert!(
        stderr(&o).contains("search.budget (was 1, now 2)"),
        "{}",
        stderr(&o)
    );
    // Item 6: a second `generate --resume` while another holds this shard.
    let held = lock(
        &lock_path(&d.join("out"), "generate-0-of-1"),
        "the test's holder",
    )
    .expect("the lock is free");
    let o = generate(&d, QUICK, &["--resume"]);
    expect_exit(&o, 2, "a held sweep");
    assert!(
        stderr(&o).contains("the test's holder")
            && stderr(&o).contains(&format!("pid {}", std::process::id())),
        "{}",
        stderr(&o)
    );
    drop(held);
    expect_exit(
        &generate(&d, QUICK, &["--resume"]),
        0,
        "resumed as it began",
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn sweep_sizes_past_their_caps_exit_2_naming_the_key() {
    let d = workdir("sizes");
    // Item 8: a trillion seeds aborted the process; 1e8 variations grew without bound.
    for (text, key) in [
        (
            QUICK.replace("jobs = 1", "jobs = 1\nseeds = 1000000000000"),
            "sweep.seeds",
        ),
        (
            QUICK.replace("jobs = 1", "jobs = 1\nvariations = 100000000"),
            "sweep.variations",
        ),
        (
            QUICK.replace("budget = 1", "budget = 1\nbatch = 1000000000"),
            "search.batch",
        ),
    ] {
        let o = generate(&d, &text, &[]);
        expect_exit(&o, 2, key);
        assert!(stderr(&o).contains(key), "{key}: {}", stderr(&o));
    }
    let _ = std::fs::remove_dir_all(d);
}

// The generated programs of the scenes crate's tests, here in the sandbox itself.
#[path = "../../scenes/tests/hostile/programs.rs"]
mod programs;

/// Runs `cases` generated programs, memory bombs included, through the binary's worker: each
/// must give a plan or a program error within the message cap, never an internal failure
/// (the worker's address-space cap turns a bomb into a budget error).
fn sandbox_fuzz(cases: u32) {
    use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
    use scenes::program::isolate::{Worker, evaluate_isolated};
    use scenes::program::{ErrorKind, Limits, MAX_MESSAGE_BYTES};
    let lib = scenes::SceneLibrary::builtin().expect("scenes");
    let t = lib
        .task(&scenes::TaskId::parse(super::PPP2).expect("id"))
        .expect("task");
    let w = Worker {
        program: PathBuf::from(env!("CARGO_BIN_EXE_motiondisco")),
        args: vec!["__plan-worker".into()],
    };
    // The defaults' shape; a smaller step budget and address space so that runaway programs
    // and memory bombs end sooner.
    let l = Limits {
        max_steps: 20_000,
        worker_memory_bytes: 256 << 20,
        ..Limits::default()
    };
    let mut runner = TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(50),
        failure_persistence: None,
        ..Config::default()
    });
    let r = runner.run(&programs::program(programs::Memory::Hostile), |src| {
        match evaluate_isolated(&w, &t.scene, &src, &l) {
            Ok((plan, info)) => {
                if plan.len() > l.max_helper_modes || info.steps > l.max_steps {
                    return Err(TestCaseError::fail(format!(
                        "{} modes, {} steps",
                        plan.len(),
                        info.steps
                    )));
                }
            }
            Err(e) if e.kind == ErrorKind::Internal => {
                return Err(TestCaseError::fail(format!("internal: {}", e.message)));
            }
            Err(e) if e.message.len() > MAX_MESSAGE_BYTES => {
                return Err(TestCaseError::fail(format!(
                    "{} bytes of message",
                    e.message.len()
                )));
            }
            Err(_) => {}
        }
        Ok(())
    });
    if let Err(e) = r {
        panic!("{e}");
    }
}

#[test]
fn generated_programs_in_the_sandbox_give_a_plan_or_a_program_error() {
    // A CI-sized run: each case starts a worker process.
    sandbox_fuzz(100);
}

#[test]
#[ignore = "10 000 worker processes take minutes: the slow set"]
fn ten_thousand_generated_programs_in_the_sandbox_give_a_plan_or_a_program_error() {
    sandbox_fuzz(10_000);
}
