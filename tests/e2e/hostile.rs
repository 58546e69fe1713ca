//! Hostile servers and plugins behind whole runs (issue 50): endless retry-after, a refused
//! key, a plugin that crashes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;

use super::PPP2;
use super::loopback_server::{Fault, Server};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("md-backends-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn loopback() -> (tokio::runtime::Runtime, Server) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let server = rt.block_on(Server::start());
    (rt, server)
}

/// A new walk length per reply (a repeat would not count against the budget).
fn walking_replies(server: &Server) {
    let n = AtomicUsize::new(1);
    server.answer_with(move |_| {
        let k = n.fetch_add(1, Ordering::Relaxed);
        format!(
            "```python\nplan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}\n# EVOLVE-BLOCK-START\nwalk(plan, {k})\n# EVOLVE-BLOCK-END\nreturn plan\n```\n"
        )
    });
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `search --json` at the rules stage through the OpenAI-format server at `url`.
fn openai_search(url: &str, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(["search", PPP2, "--backend", "openai", "--base-url", url])
        .args(["--model", "m", "--stage", "rules", "--json"])
        .args(extra)
        .env_remove("OPENAI_API_KEY")
        .output()
        .expect("motiondisco runs")
}

fn json_of(out: &std::process::Output) -> Value {
    assert_eq!(out.status.code(), Some(0), "stderr: {}", stderr(out));
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn a_server_asking_for_an_endless_wait_ends_the_search_at_its_wall_time() {
    let (_rt, server) = loopback();
    // Every answer a 429 asking for 1e20 s (which overflowed `Duration` and ended the run
    // with exit 1) or for a wait until the year 9999 as an HTTP date (which outlasted
    // --wall-time).
    let date = "Fri, 31 Dec 9999 23:59:59 GMT".to_string();
    server.inject((0..200).map(|i| match i % 2 {
        0 => Fault::Status(429, Some(1e20)),
        _ => Fault::Header(429, "retry-after", date.clone()),
    }));
    let url = format!("{}/v1", server.url());
    let t0 = Instant::now();
    let out = openai_search(&url, &["--budget", "4", "--wall-time", "1.5"]);
    let dt = t0.elapsed();
    let v = json_of(&out);
    assert_eq!(v["stop"], "wall_time", "{v}");
    assert_eq!(v["nodes"], 0, "{v}");
    assert!(
        v["backend"]["rate_limited"].as_u64().unwrap_or(0) >= 1,
        "{v}"
    );
    // A hang guard, not a speed target: the server asked for waits of years.
    assert!(dt < Duration::from_secs(120), "{dt:?}");
}

/// A sweep of the e2e test scene through `url`, written beside the output directory.
fn http_sweep(dir: &Path, url: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/scenes");
    let config = dir.join("sweep.toml");
    std::fs::write(
        &config,
        format!(
            "[sweep]\ntasks = [\"step_forward/*\"]\nseeds = 2\nscenes = [{scenes:?}]\njobs = 1\n\n\
             [search]\nbackend = \"openai\"\nbase_url = \"{url}\"\nmodel = \"m\"\nstage = \"rules\"\n\
             budget = 2\nmax_retries = 1\n"
        ),
    )
    .unwrap();
    config
}

fn generate(config: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(["generate", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(extra)
        .args(["--json"])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .env_remove("OPENAI_API_KEY")
        .output()
        .expect("motiondisco runs")
}

/// The `unit.json` files of finished units under `out`.
fn finished_units(out: &Path) -> usize {
    fn walk(d: &Path, n: &mut usize) {
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, n);
            } else if p.file_name().is_some_and(|f| f == "unit.json") {
                *n += 1;
            }
        }
    }
    let mut n = 0;
    walk(out, &mut n);
    n
}

#[test]
fn a_refused_key_stops_the_run_with_exit_2_and_leaves_the_units_to_resume() {
    let (_rt, server) = loopback();
    walking_replies(&server);
    let url = format!("{}/v1", server.url());
    // Search: every call refused (it ended with exit 0 and 0 nodes, as if all were fine).
    for status in [401, 403] {
        server.inject(vec![Fault::Status(status, None); 50]);
        let out = openai_search(&url, &["--budget", "3"]);
        assert_eq!(out.status.code(), Some(2), "{status}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(
            err.contains(&format!("HTTP {status}")) && err.contains("OPENAI_API_KEY was refused"),
            "{err}"
        );
        // Refusals are not retried: one call per proposal of the first batch at most.
        server.clear();
    }
    // Generate: it marked every unit finished with 0 episodes; now it stops at the first
    // refusal and leaves the units for --resume, which finishes them once the key works.
    let dir = scratch("refused");
    let config = http_sweep(&dir, &url);
    let out = dir.join("out");
    server.inject(vec![Fault::Status(401, None); 50]);
    let first = generate(&config, &out, &[]);
    assert_eq!(first.status.code(), Some(2), "{}", stderr(&first));
    assert!(stderr(&first).contains("refused"), "{}", stderr(&first));
    assert_eq!(finished_units(&out), 0);
    server.clear();
    let again = generate(&config, &out, &["--resume"]);
    let v = json_of(&again);
    assert_eq!(finished_units(&out), 2, "{v}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_crashing_plugin_costs_one_proposal_not_the_search() {
    let lib = super::plugin_build::build_example_plugin();
    let out = Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args(["search", PPP2, "--backend"])
        .arg(format!("plugin:{}", lib.display()))
        .args([
            "--stage", "rules", "--budget", "4", "--batch", "4", "--json",
        ])
        // Slots 0 and 1 are the roots: the batch's second proposal (slot 3) segfaults on
        // every attempt, the others answer.
        .env("MOTIONDISCO_EXAMPLE_PLUGIN_CRASH_TAG", "3.")
        .output()
        .expect("runs");
    // Before: the segfault ended the whole process (signal 11, no summary).
    let v = json_of(&out);
    assert_eq!(v["failed_proposals"], 1, "{v}");
    assert_eq!(v["model"], "example-plugin/1");
    // The other proposals of the batch and the batches after it were served by new hosts.
    assert!(v["llm_calls"].as_u64().unwrap_or(0) >= 4, "{v}");
}
