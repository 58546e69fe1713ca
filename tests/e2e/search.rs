//! `motiondisco search`: the summary, the files under --out, resume after a kill, record and
//! replay, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use super::{PPP2, motiondisco};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("md-search-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json_of(out: &std::process::Output) -> Value {
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("search --json prints one JSON object")
}

const ID: &str = "parkour_pick_place_2.default.place_box_on_table";

fn nodes_file(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("meta/nodes/{ID}.s{seed}.parquet"))
}

fn state_file(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("searches/{ID}.s{seed}.json"))
}

/// The nodes table without its wall-clock columns.
fn tree(out: &Path, seed: u64) -> Vec<datasets::nodes::Summary> {
    datasets::nodes::read_summary(&nodes_file(out, seed)).expect("nodes table")
}

#[test]
fn a_builtin_search_finds_kinematically_feasible_plans_and_writes_its_tree() {
    let out = scratch("ik");
    let dir = out.to_str().unwrap();
    let v = json_of(&motiondisco(&[
        "search",
        PPP2,
        "--backend",
        "builtin",
        "--budget",
        "6",
        "--seed",
        "1",
        "--out",
        dir,
        "--json",
    ]));
    for key in [
        "nodes",
        "valid",
        "valid_pct",
        "best_score",
        "best_cost",
        "first_valid_s",
        "first_valid_node",
        "llm_calls",
        "tokens",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["nodes"], 6);
    assert_eq!(v["stop"], "nodes");
    // The template plan is kinematically feasible: the search reaches the top of the ik band.
    assert!(v["feasible"].as_u64().unwrap() >= 1, "{v}");
    assert_eq!(v["best_score"], 2.0);
    assert!(v["llm_calls"].as_u64().unwrap() >= 6);
    let rows = tree(&out, 1);
    // Two roots (one per island) and six evaluated children, each child's parent an earlier
    // node; children that repeat an earlier program are kept in the table but not counted.
    assert_eq!(rows.iter().filter(|r| r.parent.is_none()).count(), 2);
    // A repeat names an earlier node with its program, and only such rows are repeats.
    for (i, r) in rows.iter().enumerate() {
        let earlier = rows[..i].iter().find(|e| e.program == r.program);
        if r.parent.is_some() && !r.program.is_empty() {
            assert_eq!(r.repeat_of, earlier.map(|e| e.node_id), "node {i}");
        }
    }
    let repeats = rows.iter().filter(|r| r.repeat_of.is_some()).count();
    assert_eq!(rows.iter().filter(|r| r.evaluated()).count(), 6);
    assert_eq!(v["repeats"].as_u64(), Some(repeats as u64));
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.node_id, i as u64);
        assert!(r.parent.is_none_or(|p| p < r.node_id));
    }
    assert!(rows.iter().any(|r| r.band == "ik" && r.score == 2.0));
    assert!(state_file(&out, 1).exists());
    let _ = std::fs::remove_dir_all(out);
}

/// `search PPP2 --stage rules --json` with `backend`, `seed` and `budget`, writing to `dir`.
fn search_cmd(backend: &str, seed: u64, budget: usize, dir: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motiondisco"));
    c.args([
        "search",
        PPP2,
        "--backend",
        backend,
        "--stage",
        "rules",
        "--json",
    ]);
    c.args(["--budget", &budget.to_string(), "--seed", &seed.to_string()]);
    c.arg("--out").arg(dir).args(extra);
    c
}

fn search_rules(dir: &Path, budget: usize, extra: &[&str]) -> Command {
    search_cmd("builtin", 3, budget, dir, extra)
}

#[test]
fn a_killed_search_resumes_to_the_tree_of_an_uninterrupted_one() {
    let (a, b) = (scratch("whole"), scratch("killed"));
    // Within what the builtin proposes at this stage before it runs out of new programs.
    let budget = 60;
    let whole = search_rules(&a, budget, &[]).output().expect("runs");
    let whole = json_of(&whole);
    assert_eq!(whole["nodes"], 60);

    let mut child = search_rules(&b, budget, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    // Kill it once a few batches are saved, while it is still running.
    let t0 = Instant::now();
    let state = state_file(&b, 3);
    let mut batches = 0;
    while batches < 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no batch was saved"
        );
        std::thread::sleep(Duration::from_millis(5));
        if let Ok(bytes) = std::fs::read(&state)
            && let Ok(v) = serde_json::from_slice::<Value>(&bytes)
        {
            batches = v["state"]["tree"]["batches"].as_u64().unwrap_or(0);
        }
    }
    assert!(
        child.try_wait().expect("status").is_none(),
        "finished before the kill"
    );
    child.kill().expect("kill");
    let _ = child.wait();
    assert!(
        !nodes_file(&b, 3).exists(),
        "the tree is written when the search ends"
    );

    // Without --resume the saved search is not overwritten.
    let again = search_rules(&b, budget, &[]).output().expect("runs");
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));

    let resumed = json_of(
        &search_rules(&b, budget, &["--resume"])
            .output()
            .expect("runs"),
    );
    assert_eq!(resumed["nodes"], 60);
    assert_eq!(tree(&a, 3), tree(&b, 3));
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_recorded_search_replays_to_the_same_tree_offline() {
    let (a, b) = (scratch("record"), scratch("replay"));
    let file = a.with_extension("jsonl");
    let _ = std::fs::remove_file(&file);
    let rec = format!("record:{}", file.display());
    let v = json_of(
        &search_cmd(&rec, 4, 16, &a, &["--record-backend", "builtin"])
            .output()
            .expect("runs"),
    );
    assert_eq!(v["nodes"], 16);
    let rep = format!("replay:{}", file.display());
    let w = json_of(&search_cmd(&rep, 4, 16, &b, &[]).output().expect("runs"));
    assert_eq!(w["llm_calls"], v["llm_calls"]);
    assert_eq!(tree(&a, 4), tree(&b, 4));
    // Another seed asks other questions: the strict replay names the missing one (exit 2).
    let c = scratch("replay-miss");
    let out = search_cmd(&rep, 5, 16, &c, &[]).output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no recorded reply"), "{err}");
    // What was finished before the miss is kept.
    assert!(state_file(&c, 5).exists());
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
    let _ = std::fs::remove_file(file);
}

#[test]
fn bad_search_input_is_named_and_exits_2() {
    let cases: [(&[&str], &str); 4] = [
        (&["search", PPP2, "--backend", "gemini"], "--backend gemini"),
        (
            &["search", PPP2, "--backend", "builtin", "--resume"],
            "--resume needs --out",
        ),
        (
            &["search", "no_such_scene/default/x", "--backend", "builtin"],
            "no_such_scene",
        ),
        (
            &["search", PPP2, "--backend", "builtin", "--batch", "0"],
            "--batch",
        ),
    ];
    for (args, says) in cases {
        let out = motiondisco(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// The loopback server, on a runtime of its own that lives as long as the test keeps it.
fn loopback() -> (tokio::runtime::Runtime, super::loopback_server::Server) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let server = rt.block_on(super::loopback_server::Server::start());
    (rt, server)
}

#[test]
fn a_search_through_a_faulty_server_survives_and_counts_every_fault() {
    use super::loopback_server::Fault;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let (_rt, server) = loopback();
    let n = AtomicUsize::new(0);
    server.answer_with(move |_| {
        let k = n.fetch_add(1, Ordering::Relaxed) % 4 + 1;
        format!(
            "Plan: walk {k} steps.\n\n```python\nplan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}\n# EVOLVE-BLOCK-START\nwalk(plan, {k})\n# EVOLVE-BLOCK-END\nreturn plan\n```\n"
        )
    });
    server.inject([
        Fault::Status(429, Some(0.1)),
        Fault::Status(500, None),
        Fault::Status(529, None),
        Fault::Slow(Duration::from_millis(1500)),
        Fault::Truncated,
        Fault::NotJson,
        Fault::WrongShape,
    ]);
    let url = format!("{}/v1", server.url());
    let v = json_of(&motiondisco(&[
        "search",
        PPP2,
        "--backend",
        "openai",
        "--base-url",
        &url,
        "--model",
        "local-test",
        "--stage",
        "rules",
        "--budget",
        "4",
        "--batch",
        "1",
        "--timeout",
        "0.5",
        "--max-retries",
        "2",
        "--json",
    ]));
    assert_eq!(v["nodes"], 4, "{v}");
    assert_eq!(v["model"], "local-test");
    let b = &v["backend"];
    for (key, at_least) in [
        ("rate_limited", 1),
        ("server_errors", 1),
        ("overloaded", 1),
        ("timeouts", 1),
        ("malformed", 2),
        ("retries", 4),
    ] {
        assert!(b[key].as_u64().unwrap_or(0) >= at_least, "{key}: {b}");
    }
    // Tokens of the replies that came through are counted in the summary.
    assert!(v["tokens"].as_u64().unwrap() >= 4 * 120, "{v}");
    // Three attempts per request: the faults outlast some requests, and the search resamples.
    assert!(b["failed"].as_u64().unwrap_or(0) >= 1, "{b}");
    // Every request went to the chat endpoint with the model asked for.
    let seen = server.seen();
    assert!(seen.len() >= 4 + 7, "{}", seen.len());
    assert!(
        seen.iter()
            .all(|s| s.path == "/v1/chat/completions" && s.body["model"] == "local-test")
    );
}

#[test]
fn a_search_through_the_anthropic_api_sends_the_key_and_never_writes_it() {
    let (_rt, server) = loopback();
    // A new walk length per reply: repeats would not count against the budget.
    let replies = std::sync::atomic::AtomicUsize::new(1);
    server.answer_with(move |_| {
        let n = replies.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        format!("Plan: walk.\n\n```python\nplan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}\n# EVOLVE-BLOCK-START\nwalk(plan, {n})\n# EVOLVE-BLOCK-END\nreturn plan\n```\n")
    });
    let out = scratch("anthropic");
    let key = "sk-ant-test-5f1e9c";
    let run = Command::new(env!("CARGO_BIN_EXE_motiondisco"))
        .args([
            "search",
            PPP2,
            "--backend",
            "anthropic",
            "--base-url",
            &server.url(),
        ])
        .args([
            "--model",
            "claude-test",
            "--stage",
            "rules",
            "--budget",
            "3",
            "--json",
        ])
        .arg("--out")
        .arg(&out)
        .env("ANTHROPIC_API_KEY", key)
        .output()
        .expect("runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    let v = json_of(&run);
    assert_eq!(v["nodes"], 3);
    assert_eq!(v["model"], "claude-test");
    let seen = server.seen();
    assert!(
        seen.iter()
            .all(|s| s.path == "/v1/messages" && s.header("x-api-key") == Some(key))
    );
    assert!(seen.iter().all(|s| s.header("anthropic-version").is_some()));
    // 100 prompt and 20 reply tokens per exchange, as the server counts them.
    assert_eq!(v["tokens"].as_u64(), Some(120 * seen.len() as u64));
    assert!(!text.contains(key));
    for f in [state_file(&out, 0), nodes_file(&out, 0)] {
        let bytes = std::fs::read(&f).expect("written");
        assert!(
            !bytes.windows(key.len()).any(|w| w == key.as_bytes()),
            "{}",
            f.display()
        );
    }
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_search_through_the_example_plugin_uses_its_embeddings() {
    let lib = super::plugin_build::build_example_plugin();
    let spec = format!("plugin:{}", lib.display());
    let out = scratch("plugin");
    let v = json_of(&search_cmd(&spec, 2, 4, &out, &[]).output().expect("runs"));
    assert_eq!(v["model"], "example-plugin/1");
    assert_eq!(v["embeddings"], "backend");
    // The plugin hands back its parent unchanged: every child copies a node of its island,
    // so each is rejected, resampled three times, and kept (four calls per child), and each
    // is a repeat that spends none of the budget. Batches of four such children, as many as
    // it takes the search to see that the backend has nothing new.
    assert_eq!(v["nodes"], 0, "{v}");
    assert_eq!(v["stop"], "exhausted");
    let rows = tree(&out, 2);
    assert_eq!(rows.len(), 2 + 4 * 5);
    assert_eq!(v["repeats"], 4 * 5);
    assert_eq!(v["llm_calls"], 16 * 5, "{v}");
    let _ = std::fs::remove_dir_all(out);
}

/// `ablate`: the three variants of Table 1 per task, SC at one node, as JSON and as the
/// table, at the rules stage (the columns that need the TO come from the same summaries).
#[test]
fn ablate_runs_the_three_variants_on_each_task_and_prints_table_1() {
    let tasks = [PPP2, "box_stacking/default/stack_three"];
    let args = |json: bool| {
        let mut a = vec![
            "ablate",
            "--backend",
            "builtin",
            "--budget",
            "3",
            "--stage",
            "rules",
            "--seed",
            "2",
        ];
        for t in tasks {
            a.extend(["--task", t]);
        }
        if json {
            a.push("--json");
        }
        a
    };
    let v = json_of(&motiondisco(&args(true)));
    assert_eq!(
        (v["budget"].as_u64(), v["seed"].as_u64()),
        (Some(3), Some(2))
    );
    let rows = v["tasks"].as_array().expect("tasks");
    assert_eq!(rows.len(), 2, "{v}");
    for (row, id) in rows.iter().zip(tasks) {
        assert_eq!(row["task"], id);
        let runs = &row["runs"];
        // The single call is one node; the searches spend the budget (or run dry).
        assert_eq!(runs["SC"]["nodes"], 1, "{row}");
        for k in ["MD w/o TF", "MD"] {
            let n = runs[k]["nodes"].as_u64().expect("nodes");
            assert!((1..=3).contains(&n), "{k}: {row}");
            assert!(runs[k]["llm_calls"].as_u64().unwrap() >= n, "{k}: {row}");
            for key in ["valid_pct", "best_score", "first_valid_s", "best_cost"] {
                assert!(runs[k].get(key).is_some(), "{k} lacks {key}: {row}");
            }
        }
        // The rules stage scores below the ik band (2) and never reaches valid.
        for k in ["SC", "MD w/o TF", "MD"] {
            let b = runs[k]["best_score"].as_f64().expect("best_score");
            assert!(b > 0.0 && b <= 2.0, "{k}: {row}");
            assert_eq!(runs[k]["valid"], 0, "{k}: {row}");
        }
    }
    let out = motiondisco(&args(false));
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("MD w/o TF") && text.contains("SC cost"),
        "{text}"
    );
    for id in tasks {
        assert_eq!(
            text.lines().filter(|l| l.starts_with(id)).count(),
            1,
            "{text}"
        );
    }
}
