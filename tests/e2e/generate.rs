//! `motiondisco generate`, `export` and `inspect`: a builtin sweep end to end, the dataset
//! read back and checked in Python (pyarrow, numpy), exports loaded with numpy, a killed sweep
//! resumed and a sharded one, both to the same dataset as one uninterrupted run.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use serde_json::Value;

use super::motiondisco;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("md-generate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn sweep_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/sweeps/step_forward.toml")
}

fn generate(out: &Path, extra: &[&str]) -> Command {
    generate_with(&sweep_config(), out, extra)
}

fn generate_with(config: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motiondisco"));
    c.args(["generate", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(extra)
        // A Slurm array around the test run must not shard the test's sweeps.
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT");
    c
}

/// The sum of `field` over the units of a `generate --json` summary.
fn unit_total(v: &Value, field: &str) -> u64 {
    v["units"]
        .as_array()
        .expect("units")
        .iter()
        .map(|u| u[field].as_u64().expect(field))
        .sum()
}

fn run_ok(mut c: Command) -> Value {
    let out = c.output().expect("motiondisco runs");
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

/// The uninterrupted, unsharded sweep every test compares against (run once).
fn whole() -> &'static (PathBuf, Value) {
    static WHOLE: OnceLock<(PathBuf, Value)> = OnceLock::new();
    WHOLE.get_or_init(|| {
        let dir = scratch("whole");
        let v = run_ok(generate(&dir, &["--json"]));
        (dir, v)
    })
}

/// What must not differ between two runs of the sweep: the frames file byte for byte and
/// every episode's metadata but its wall-clock fields.
fn contents(dir: &Path) -> (Vec<u8>, Vec<datasets::episodes::EpisodeMeta>) {
    let bytes = std::fs::read(dir.join("data/chunk-000/file-000.parquet")).expect("data file");
    let ds = datasets::lerobot::Dataset::open(dir).expect("the dataset opens");
    let metas = ds
        .episodes
        .into_iter()
        .map(|(mut m, _)| {
            m.found_s = 0.0;
            m.to_s = 0.0;
            m
        })
        .collect();
    (bytes, metas)
}

fn python() -> String {
    std::env::var("MOTIONDISCO_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Whether `python -c "import {modules}"` succeeds; when the environment variable `require`
/// is 1 (CI), it must, else the test fails with `install` as the remedy.
fn imports(python: &str, modules: &str, require: &str, install: &str) -> bool {
    let ok = Command::new(python)
        .args(["-c", &format!("import {modules}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var(require).as_deref() != Ok("1"),
            "{require}=1 but `{python} -c 'import {modules}'` fails: {install}"
        );
        // Straight to the terminal: `eprintln!` is captured, and a passing test's output
        // is never shown.
        let _ = writeln!(
            std::io::stderr(),
            "skipped the checks that need {modules}: {install}"
        );
    }
    ok
}

/// Whether pyarrow and numpy import; in CI (MOTIONDISCO_REQUIRE_PYARROW=1) they must.
fn pyarrow_available() -> bool {
    imports(
        &python(),
        "pyarrow, numpy",
        "MOTIONDISCO_REQUIRE_PYARROW",
        "pip install pyarrow numpy",
    )
}

/// The Python that has `lerobot` (MOTIONDISCO_LEROBOT_PYTHON, else the one of the checks).
fn lerobot_python() -> String {
    std::env::var("MOTIONDISCO_LEROBOT_PYTHON").unwrap_or_else(|_| python())
}

/// Whether LeRobot's loader imports; in CI (MOTIONDISCO_REQUIRE_LEROBOT=1) it must.
fn lerobot_available() -> bool {
    imports(
        &lerobot_python(),
        "lerobot.datasets.lerobot_dataset",
        "MOTIONDISCO_REQUIRE_LEROBOT",
        "see the lerobot pip lines of .ci/run",
    )
}

fn check_py(args: &[&Path]) {
    run_py(&python(), "check_dataset.py", args);
}

fn run_py(python: &str, script: &str, args: &[&Path]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/python")
        .join(script);
    let out = Command::new(python)
        .arg(path)
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script} {:?}: {}{}",
        args,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprint!("{}", String::from_utf8_lossy(&out.stdout));
}

#[test]
fn a_builtin_sweep_writes_a_dataset_that_pyarrow_reads_and_checks() {
    let (dir, v) = whole();
    assert_eq!(v["units_total"], 2);
    assert_eq!(v["dataset_units"], 2);
    // Two seeds may find the same trajectory, which is stored once.
    let episodes = v["episodes"].as_u64().expect("episodes");
    assert!(episodes >= 1, "{v}");
    for u in v["units"].as_array().expect("units") {
        // Six evaluated children, unless the builtin ran out of new programs first (the
        // scene's start meets its goal, so most rewrites give the root's program back).
        let nodes = u["nodes"].as_u64().expect("nodes");
        assert!((1..=6).contains(&nodes), "{u}");
        assert!(u["episodes"].as_u64() <= u["valid"].as_u64(), "{u}");
    }
    for f in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/robot.json",
        "meta/manifest.json",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/nodes/step_forward.default.stand_forward.s0.parquet",
        "meta/nodes/step_forward.default.stand_forward.s1.parquet",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(dir.join("meta/manifest.json")).expect("manifest"))
            .expect("JSON");
    assert!(
        manifest["config"]
            .as_str()
            .is_some_and(|c| c.contains("step_forward/*"))
    );
    assert_eq!(manifest["units_finished"], 2);
    assert!(manifest["versions"]["motiondisco"].is_string());

    // inspect agrees with the sweep's summary.
    let out = motiondisco(&["inspect", dir.to_str().expect("path"), "--json"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ins: Value = serde_json::from_slice(&out.stdout).expect("inspect --json");
    assert_eq!(ins["episodes"].as_u64(), Some(episodes));
    let t = &ins["tasks"][0];
    assert_eq!(t["task"], "step_forward/default/stand_forward");
    assert_eq!(t["searches"], 2);
    let nodes = unit_total(v, "nodes");
    assert_eq!(t["nodes"].as_u64(), Some(nodes));
    assert!(
        t["distinct_plans"].as_u64() >= Some(1) && t["distinct_plans"].as_u64() <= Some(episodes)
    );
    // Distinct episodes: one per trajectory hash, the repeats of the seeds merged into them
    // with their nodes; the units found as many as are stored plus those merged.
    assert_eq!(t["distinct_trajectories"].as_u64(), Some(episodes));
    let found = unit_total(&v, "episodes");
    assert_eq!(
        manifest["duplicate_episodes_merged"].as_u64(),
        Some(found - episodes)
    );
    assert!(t["source_nodes"].as_u64() >= Some(found));
    if episodes >= 2 {
        assert!(t["joint_distance"]["min"].as_f64() > Some(0.0), "{t}");
    }

    // Plots, PNG and SVG of each: per task the feet and hands of every episode (4 bodies × 3
    // axes, one line each) with its contact lanes, per search the progress per island; and
    // the summary page that shows them.
    let plots = scratch("plots");
    let out = motiondisco(&[
        "inspect",
        dir.to_str().expect("path"),
        "--plots",
        plots.to_str().expect("path"),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stem = "step_forward.default.stand_forward_end_effectors";
    let svg = std::fs::read_to_string(plots.join(format!("{stem}.svg"))).expect("the plot");
    // Series are the paths not drawn in the grid's grey (frames and ticks).
    let grey = svg.matches("stroke=\"#888888\"").count();
    assert_eq!((svg.matches("<path").count() - grey) as u64, 12 * episodes);
    // Both feet touch the ground at some time in every episode: a lane interval under each
    // of their six panels.
    let legend_and_background = 1 + episodes as usize;
    assert!(svg.matches("<rect").count() - legend_and_background >= 6 * episodes as usize);
    let mut pngs = vec![plots.join(format!("{stem}.png"))];
    for seed in [0, 1] {
        let base = format!("step_forward.default.stand_forward.s{seed}_search");
        let f = plots.join(format!("{base}.svg"));
        assert!(
            std::fs::read_to_string(&f).is_ok_and(|s| s.contains("<path")),
            "{}",
            f.display()
        );
        pngs.push(plots.join(format!("{base}.png")));
    }
    let html = std::fs::read_to_string(plots.join("index.html")).expect("index.html");
    for p in &pngs {
        let name = p.file_name().and_then(|n| n.to_str()).expect("name");
        assert!(
            html.contains(&format!("src=\"{name}\"")),
            "index.html lacks {name}"
        );
    }
    // One table row per episode, and nothing fetched from elsewhere.
    assert_eq!(html.matches("<tr><td>").count() as u64, episodes);
    assert!(!html.contains("http://") && !html.contains("https://"));

    // Exports, one file per episode in each format.
    let ex = scratch("exports");
    let mut dirs = Vec::new();
    for f in ["beyondmimic", "mjlab", "lafan-csv"] {
        let d = ex.join(f);
        let out = motiondisco(&[
            "export",
            dir.to_str().expect("path"),
            "--format",
            f,
            "--out",
            d.to_str().expect("path"),
        ]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let n = std::fs::read_dir(&d).expect("export dir").count() as u64;
        assert_eq!(n, episodes, "{f}: one file per episode");
        dirs.push(d);
    }
    let out = motiondisco(&[
        "export",
        dir.to_str().expect("path"),
        "--format",
        "bvh",
        "--out",
        "x",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("beyondmimic"));

    if pyarrow_available() {
        check_py(&[Path::new("dataset"), dir]);
        check_py(&[Path::new("exports"), dir, &dirs[0], &dirs[1], &dirs[2]]);
        let mut png = vec![Path::new("png")];
        png.extend(pngs.iter().map(PathBuf::as_path));
        check_py(&png);
    }
    if lerobot_available() {
        run_py(&lerobot_python(), "check_lerobot.py", &[dir]);
    }
    let _ = std::fs::remove_dir_all(ex);
    let _ = std::fs::remove_dir_all(plots);
}

#[test]
fn a_killed_sweep_resumes_and_two_shards_union_to_the_uninterrupted_dataset() {
    let (a, _) = whole();
    let want = contents(a);
    assert!(!want.1.is_empty());

    // Two shards into one directory.
    let b = scratch("shards");
    run_ok(generate(&b, &["--shard", "0/2"]));
    let half = datasets::lerobot::Dataset::open(&b).expect("opens");
    assert!(
        half.episodes.iter().all(|(m, _)| m.unit == 0),
        "shard 0 of 2 runs unit 0 only"
    );
    run_ok(generate(&b, &["--shard", "1/2"]));
    assert!(
        contents(&b) == want,
        "the two shards' union differs from the whole sweep"
    );

    // Killed after its first checkpoint, then resumed.
    let c = scratch("killed");
    let mut child = generate(&c, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let t0 = Instant::now();
    // A saved state (`searches/<id>.json`), not the temporary file its atomic write renames:
    // killed before the rename, the sweep has begun nothing and starts afresh.
    while !c.join("searches").read_dir().is_ok_and(|mut d| {
        d.any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "json")))
    }) {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no search state was saved"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let killed_while_running = child.try_wait().expect("status").is_none();
    child.kill().expect("kill");
    let _ = child.wait();
    assert!(killed_while_running, "the sweep finished before the kill");
    // Without --resume the begun sweep is not overwritten.
    let again = generate(&c, &[]).output().expect("runs");
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    run_ok(generate(&c, &["--resume"]));
    assert!(
        contents(&c) == want,
        "the resumed sweep differs from the uninterrupted one"
    );
    // No temporary file is left behind anywhere.
    let mut stack = vec![c.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("dir").flatten() {
            let p = e.path();
            assert!(
                !p.to_string_lossy().ends_with(".tmp"),
                "{} left behind",
                p.display()
            );
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
    for d in [b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn bad_sweep_input_is_named_and_exits_2() {
    let d = scratch("bad");
    std::fs::create_dir_all(&d).expect("dir");
    let cases = [
        (
            "[sweep]\ntasks = [\"step_forward/*\"]\n[search]\nbackend = \"builtin\"\nbudgt = 2\n",
            "budgt",
        ),
        (
            "[sweep]\ntasks = [\"nowhere/*\"]\n[search]\nbackend = \"builtin\"\n",
            "matches no task",
        ),
        (
            "[sweep]\ntasks = [\"banana/*\"]\nseeds = 0\n[search]\nbackend = \"builtin\"\n",
            "sweep.seeds",
        ),
        (
            "[sweep]\ntasks = [\"banana/*\"]\n[search]\nbackend = \"carrier-pigeon\"\n",
            "search.backend",
        ),
    ];
    for (i, (text, says)) in cases.iter().enumerate() {
        let cfg = d.join(format!("bad{i}.toml"));
        std::fs::write(&cfg, text).expect("write");
        let out = Command::new(env!("CARGO_BIN_EXE_motiondisco"))
            .args(["generate", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(d.join("out"))
            .output()
            .expect("runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{text}: {err}");
        assert!(err.contains(says), "{text}: {err}");
    }
    // A directory holds one sweep: another configuration is refused, even with --resume.
    let quick = |budget: usize| {
        let cfg = d.join(format!("quick{budget}.toml"));
        let text = format!(
            "[sweep]\ntasks = [\"banana/*\"]\n[search]\nbackend = \"builtin\"\nstage = \"rules\"\nbudget = {budget}\n"
        );
        std::fs::write(&cfg, text).expect("write");
        Command::new(env!("CARGO_BIN_EXE_motiondisco"))
            .args(["generate", "--resume", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(d.join("quick"))
            .output()
            .expect("runs")
    };
    let first = quick(1);
    assert_eq!(
        first.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let other = quick(2);
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("another configuration"));
    let out = generate(&d.join("out"), &["--shard", "3/2"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--shard"));
    let _ = std::fs::remove_dir_all(d);
}

/// The README's first command (sweeps/quickstart.toml, four seeds) in a debug build takes
/// minutes: `cargo test -p generator --test e2e -- --ignored quickstart`.
#[test]
#[ignore = "the README's quickstart sweep takes minutes in a debug build"]
fn the_readme_quickstart_dataset_is_distinct_and_loads_in_lerobot() {
    let dir = scratch("quickstart");
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sweeps/quickstart.toml");
    let c = generate_with(&cfg, &dir, &["--json"]);
    let v = run_ok(c);
    let found = unit_total(&v, "episodes");
    let ds = datasets::lerobot::Dataset::open(&dir).expect("the dataset opens");
    let mut hashes: Vec<(&str, &str)> = ds
        .episodes
        .iter()
        .map(|(m, _)| (m.task_id.as_str(), m.trajectory_hash.as_str()))
        .collect();
    let stored = hashes.len();
    hashes.sort_unstable();
    hashes.dedup();
    assert_eq!(hashes.len(), stored, "two stored episodes share a hash");
    let sources: usize = ds.episodes.iter().map(|(m, _)| m.sources.len()).sum();
    assert!(sources as u64 >= found);
    eprintln!(
        "quickstart: {found} episodes found by the searches, {stored} distinct stored, {sources} source nodes"
    );
    if pyarrow_available() {
        check_py(&[Path::new("dataset"), &dir]);
    }
    if lerobot_available() {
        run_py(&lerobot_python(), "check_lerobot.py", &[&dir]);
    }
    let _ = std::fs::remove_dir_all(dir);
}
