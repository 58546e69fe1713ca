//! The search loop against the builtin backend and scripted test doubles.

use std::sync::{Arc, Mutex};

use backends::{Backend, BoxFuture, Error, Request, Response, Stats, Usage};
use scenes::{SceneLibrary, Task, TaskId};

use super::tree::{Clock, Tree};
use super::*;
use crate::evaluate::{Evaluator, Runner, Stage};

const PPP2: &str = "parkour_pick_place_2/default/place_box_on_table";

fn task(id: &str) -> Task {
    let lib = SceneLibrary::builtin().expect("scenes");
    lib.task(&TaskId::parse(id).expect("id")).expect("task")
}

fn search(backend: Arc<dyn Backend>, settings: Settings, nodes: usize, workers: usize) -> Search {
    let t = task(PPP2);
    Search {
        task: PPP2.into(),
        system: crate::prompt::render(&t),
        settings,
        budget: Budget {
            nodes,
            wall_s: None,
            cost_usd: None,
        },
        workers,
        backend,
        evaluator: Arc::new(Evaluator::new(t, Stage::Rules, Runner::InProcess)),
        shared: None,
    }
}

fn builtin() -> Arc<dyn Backend> {
    Arc::new(backends::builtin::Builtin::new(
        SceneLibrary::builtin().expect("scenes"),
    ))
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

/// Runs a search to its budget; returns the states saved after every batch too.
fn grow(s: &Search, from: Option<State>) -> (State, Vec<State>) {
    let saved = Mutex::new(Vec::new());
    let state = rt().block_on(async {
        let mut state = match from {
            Some(st) => st,
            None => s.start().await,
        };
        let mut save = |st: &State| {
            saved.lock().unwrap().push(st.clone());
            Ok(())
        };
        s.run(&mut state, &mut save, &|_| {}).await.expect("search");
        state
    });
    (state, saved.into_inner().unwrap())
}

/// The tree without its wall-clock figures.
fn timeless(t: &Tree) -> Tree {
    let mut t = t.clone();
    for n in &mut t.nodes {
        n.clock = Clock::default();
    }
    t
}

#[test]
fn the_same_seed_gives_the_same_tree_with_any_number_of_workers() {
    let settings = Settings {
        seed: 5,
        ..Settings::default()
    };
    let (a, _) = grow(&search(builtin(), settings.clone(), 24, 1), None);
    let (b, _) = grow(&search(builtin(), settings.clone(), 24, 4), None);
    assert_eq!(a.tree.evaluated(), 24);
    assert_eq!(timeless(&a.tree), timeless(&b.tree));
    // The tree is a real search: several parents, both islands, more than one mutation type,
    // a migration, and programs that reach the goal band.
    let parents: std::collections::BTreeSet<_> =
        a.tree.nodes.iter().filter_map(|n| n.parent).collect();
    assert!(parents.len() >= 3, "{parents:?}");
    assert!((0..2).all(|k| a.tree.on_island(k).count() > 3));
    assert!(a.tree.migrations >= 2, "{}", a.tree.migrations);
    let kinds: std::collections::BTreeSet<_> =
        a.tree.nodes.iter().map(|n| n.mutation.name()).collect();
    assert!(kinds.len() >= 3, "{kinds:?}");
    assert!(a.tree.best().unwrap().score >= 1.0);
    // Another seed, another tree.
    let (c, _) = grow(
        &search(
            builtin(),
            Settings {
                seed: 6,
                ..settings
            },
            24,
            2,
        ),
        None,
    );
    assert_ne!(timeless(&a.tree), timeless(&c.tree));
}

/// The tree without its wall-clock figures and notes (where an evaluation came from).
fn without_origin(t: &Tree) -> Tree {
    let mut t = timeless(t);
    for n in &mut t.nodes {
        n.notes.clear();
    }
    t
}

#[test]
fn shared_evaluations_are_reused_across_searches_and_change_no_tree() {
    let shared = SharedEvaluations::default();
    let with = |seed: u64, shared: Option<SharedEvaluations>| Search {
        shared,
        ..search(
            builtin(),
            Settings {
                seed,
                ..Settings::default()
            },
            12,
            1,
        )
    };
    let (a, _) = grow(&with(5, Some(shared.clone())), None);
    // The first search finds nothing to reuse and holds each program it evaluated.
    assert!(
        a.tree
            .nodes
            .iter()
            .all(|n| !n.notes.iter().any(|x| x.starts_with(SHARED_NOTE)))
    );
    let programs: std::collections::BTreeSet<_> = a
        .tree
        .evaluated_nodes()
        .map(|n| n.program.clone())
        .collect();
    assert_eq!(shared.len(), programs.len());
    let (b, _) = grow(&with(6, Some(shared.clone())), None);
    let (c, _) = grow(&with(6, None), None);
    // Another seed's search with the evaluations shared is the search without them.
    assert_eq!(without_origin(&b.tree), without_origin(&c.tree));
    let reused: Vec<_> = b
        .tree
        .nodes
        .iter()
        .filter(|n| n.notes.iter().any(|x| x.starts_with(SHARED_NOTE)))
        .collect();
    assert!(
        !reused.is_empty(),
        "the builtin's template is in both searches"
    );
    assert!(reused.iter().all(|n| programs.contains(&n.program)));
    // Programs the first search never saw were evaluated, and held for the next.
    assert!(
        b.tree
            .evaluated_nodes()
            .any(|n| !programs.contains(&n.program))
    );
    assert!(shared.len() > programs.len());
    // A reused evaluation is charged to the clock once per program, batch-mates that
    // propose it too included: with every held evaluation made to have taken 1000 s, a
    // third search is 1000 s older for each program it reused, and only that.
    for e in shared.0.lock().unwrap().values_mut() {
        e.clock.eval_s = 1000.0;
    }
    let (d, _) = grow(&with(6, Some(shared.clone())), None);
    assert_eq!(without_origin(&d.tree), without_origin(&c.tree));
    let charged: std::collections::BTreeSet<_> = d
        .tree
        .nodes
        .iter()
        .filter(|n| n.notes.iter().any(|x| x.starts_with(SHARED_NOTE)))
        .map(|n| n.program.clone())
        .collect();
    // The template is proposed by several batch-mates of the first batch.
    let first_batch = d.tree.nodes.iter().filter(|n| n.parent.is_some()).take(4);
    assert!(first_batch.filter(|n| charged.contains(&n.program)).count() >= 2);
    let k = charged.len() as f64;
    assert!(
        d.elapsed_s >= 1000.0 * k && d.elapsed_s < 1000.0 * k + 60.0,
        "{}",
        d.elapsed_s
    );
    // The first node with a reused evaluation is created after its charge.
    let first = d
        .tree
        .nodes
        .iter()
        .find(|n| charged.contains(&n.program))
        .unwrap();
    assert!(first.clock.created_s >= 1000.0 && first.clock.eval_s == 1000.0);
}

#[test]
fn a_search_resumed_after_an_interruption_grows_the_same_tree() {
    let settings = Settings {
        seed: 9,
        ..Settings::default()
    };
    let (whole, saved) = grow(&search(builtin(), settings.clone(), 20, 2), None);
    // A kill after the second batch leaves the state saved after it.
    let at_kill = saved[1].clone();
    assert_eq!(at_kill.tree.batches, 2);
    assert_eq!(at_kill.tree.children(), 8);
    // Through the file, as `--resume` reads it.
    let dir = std::env::temp_dir().join(format!("md-resume-{}", std::process::id()));
    let path = dir.join("s.json");
    checkpoint::save(&path, &at_kill).unwrap();
    let loaded = checkpoint::load(&path).unwrap();
    assert_eq!(loaded, at_kill);
    let (resumed, _) = grow(&search(builtin(), settings, 20, 2), Some(loaded));
    assert_eq!(timeless(&resumed.tree), timeless(&whole.tree));
    let _ = std::fs::remove_dir_all(dir);
}

/// A backend that answers from a script: `f(request, call index)`.
type Script = Box<dyn Fn(&Request, usize) -> Result<String, Error> + Send + Sync>;

struct Scripted {
    f: Script,
    log: Mutex<Vec<Request>>,
    cost: f64,
}

impl Scripted {
    fn new(
        f: impl Fn(&Request, usize) -> Result<String, Error> + Send + Sync + 'static,
    ) -> Arc<Self> {
        Arc::new(Scripted {
            f: Box::new(f),
            log: Mutex::new(vec![]),
            cost: 0.0,
        })
    }

    fn requests(&self) -> Vec<Request> {
        self.log.lock().unwrap().clone()
    }
}

impl Backend for Scripted {
    fn model(&self) -> String {
        "scripted".into()
    }

    fn complete<'a>(&'a self, r: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            let i = {
                let mut log = self.log.lock().unwrap();
                log.push(r.clone());
                log.len() - 1
            };
            (self.f)(r, i).map(|text| Response {
                text,
                model: "scripted".into(),
                usage: Usage {
                    input_tokens: 100,
                    output_tokens: 10,
                },
                cost_usd: self.cost,
                latency_s: 0.0,
                retries: 0,
            })
        })
    }

    fn embed<'a>(&'a self, _t: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async { Err(Error::Unsupported("embeddings".into())) })
    }

    fn stats(&self) -> Stats {
        Stats::default()
    }
}

fn program(block: &str) -> String {
    format!(
        "```python\nplan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}\n# EVOLVE-BLOCK-START\n{block}# EVOLVE-BLOCK-END\nreturn plan\n```\n"
    )
}

fn one_island(seed: u64) -> Settings {
    Settings {
        seed,
        islands: 1,
        batch: 1,
        ..Settings::default()
    }
}

const LONG: &str = "walk(plan, 1)\nappend_mode(plan, left_ee=(15, 1), right_ee=(17, 1))\nappend_mode(plan, white_box=())\nwalk(plan, 1)\nappend_mode(plan, right_sole=())\nappend_mode(plan, right_sole=(2, 1))\nappend_mode(plan, left_sole=())\nappend_mode(plan, left_sole=(2, 1))\nwalk(plan, 1)\nappend_mode(plan, white_box=(6, 8, 1))\n";

/// The proposal slot a request's tag names (its first dot-separated field), 0 when none.
fn slot(r: &Request) -> usize {
    r.tag
        .split('.')
        .next()
        .and_then(|s| s.parse::<usize>().ok())
        .unwrap_or(0)
}

#[test]
fn near_copies_go_to_the_judge_and_rejected_ones_are_resampled() {
    // Proposal replies: the long plan, then a one-character variant of it (similar, judged
    // NOT_NOVEL), then a different plan.
    let variant = LONG.replace("white_box=(6, 8, 1)", "white_box=(6, 8, 1), left_ee=()");
    let other = "walk(plan, 2)\nappend_mode(plan, left_ee=(16, 1), right_ee=(18, 1))\n".to_string();
    let proposals = [program(LONG), program(&variant), program(&other)];
    let b = Scripted::new(move |r, _| match r.purpose {
        Purpose::Judge => Ok("NOT_NOVEL\nThe same plan with one more release.".into()),
        _ => {
            let k = slot(r);
            let attempt = r.tag.contains(".a1.") as usize;
            Ok(proposals[(k - 1 + attempt).min(2)].clone())
        }
    });
    let (state, _) = grow(&search(b.clone(), one_island(1), 2, 1), None);
    let second = &state.tree.nodes[2];
    // The variant was close to node 1, judged NOT_NOVEL, and the resample taken instead.
    let sim = novelty::cosine(
        &novelty::text_embedding(LONG),
        &novelty::text_embedding(&variant),
    );
    assert!(sim > 0.95, "{sim}");
    assert!(
        second
            .notes
            .iter()
            .any(|n| n.contains("judged NOT_NOVEL against node 1")),
        "{:?}",
        second.notes
    );
    assert_eq!(edit::evolve_block(&second.program), other);
    let judges = b
        .requests()
        .iter()
        .filter(|r| r.purpose == Purpose::Judge)
        .count();
    assert_eq!(judges, 1);
    // Calls per node: the first one proposal, the second two proposals and a judge.
    assert_eq!((state.tree.nodes[1].calls, second.calls), (1, 3));
    assert_eq!(second.input_tokens, 300);
}

#[test]
fn exact_copies_are_rejected_without_a_judge_and_kept_after_the_last_resample() {
    let b = Scripted::new(|r, _| match r.purpose {
        Purpose::Judge => Ok("NOVEL".into()),
        _ => Ok(program(LONG)),
    });
    let s = Settings {
        novelty_resamples: 2,
        ..one_island(2)
    };
    let (state, _) = grow(&search(b.clone(), s, 2, 1), None);
    let second = &state.tree.nodes[2];
    assert_eq!(second.calls, 3, "{:?}", second.notes);
    assert!(
        second
            .notes
            .iter()
            .any(|n| n.contains("kept after 3 novelty rejections"))
    );
    assert!(second.notes.iter().any(|n| n.contains("evaluation reused")));
    assert!(!b.requests().iter().any(|r| r.purpose == Purpose::Judge));
}

#[test]
fn a_patch_that_fails_is_retried_with_its_error_then_resampled() {
    let good = "Walk further.\n<<<<<<< SEARCH\n# EVOLVE-BLOCK-START\n=======\n# EVOLVE-BLOCK-START\nwalk(plan, 2)\n>>>>>>> REPLACE\n";
    let b = Scripted::new(move |r, i| {
        Ok(match i {
            0 => "<<<<<<< SEARCH\nwalk(plan, 9)\n=======\nwalk(plan, 3)\n>>>>>>> REPLACE\n".into(),
            1 => {
                // The retry quotes the error and the failed reply.
                assert_eq!(r.messages.len(), 3);
                assert!(
                    r.messages[2].content.contains("are not in the program"),
                    "{}",
                    r.messages[2].content
                );
                good.into()
            }
            _ => unreachable!(),
        })
    });
    let s = Settings {
        mix: sampling::MutationMix {
            diff: 1.0,
            full: 0.0,
            crossover: 0.0,
        },
        ..one_island(3)
    };
    let (state, _) = grow(&search(b.clone(), s.clone(), 1, 1), None);
    let n = &state.tree.nodes[1];
    assert_eq!(edit::evolve_block(&n.program), "walk(plan, 2)\n");
    assert_eq!(n.calls, 2);
    assert!(n.notes[0].contains("reply not usable"), "{:?}", n.notes);
    assert!(n.band != crate::scoring::Band::Program, "{}", n.feedback);

    // Prose every time: a retry and two resamples (2 calls each), then a node with no program
    // that is never a parent.
    let prose = Scripted::new(|_, _| Ok("I would walk to the box first.".into()));
    let (state, _) = grow(&search(prose.clone(), s, 3, 1), None);
    assert_eq!(prose.requests().len(), 3 * 6);
    for n in &state.tree.nodes[1..] {
        assert!(n.program.is_empty() && n.score == 0.0, "{n:?}");
        assert!(
            n.feedback.contains("no program came back") && n.feedback.contains("no code fence")
        );
        assert_eq!(n.parent, Some(0));
    }
}

#[test]
fn backend_faults_are_survived_counted_or_fatal_as_they_should_be() {
    // Malformed replies on two calls in three: the search goes on and notes them.
    let flaky = Scripted::new(|_, i| {
        if i % 3 != 2 {
            Err(Error::Malformed {
                url: "http://x".into(),
                reason: "truncated body".into(),
            })
        } else {
            Ok(program(&format!("walk(plan, {})\n", i / 3 + 1)))
        }
    });
    let (state, _) = grow(&search(flaky, one_island(4), 3, 1), None);
    assert_eq!(state.tree.evaluated(), 3);
    assert!(
        state.tree.nodes[1]
            .notes
            .iter()
            .any(|n| n.contains("truncated body"))
    );
    assert!(
        state
            .tree
            .nodes
            .iter()
            .skip(1)
            .any(|n| !n.program.is_empty())
    );

    // A missing replay record ends the search with the state at the last batch boundary.
    let strict = Scripted::new(|_, i| {
        if i < 2 {
            Ok(program(&format!("walk(plan, {})\n", i + 1)))
        } else {
            Err(Error::ReplayMissing {
                file: "r.jsonl".into(),
                key: "abc".into(),
                what: "x".into(),
            })
        }
    });
    let s = search(strict, one_island(5), 5, 1);
    let r = rt().block_on(async {
        let mut st = s.start().await;
        let out = s.run(&mut st, &mut |_| Ok(()), &|_| {}).await;
        (st, out)
    });
    assert!(matches!(
        r.1,
        Err(SearchError::Backend(Error::ReplayMissing { .. }))
    ));
    assert_eq!(r.0.tree.children(), 2);
    assert_eq!(r.0.tree.batches, 2);
}

#[test]
fn the_cost_ceiling_stops_the_search() {
    let b = Arc::new(Scripted {
        f: Box::new(|_, i| Ok(program(&format!("walk(plan, {})\n", i + 1)))),
        log: Mutex::new(vec![]),
        cost: 0.4,
    });
    let metered: Arc<dyn Backend> = Arc::new(backends::meter::Metered::new(
        b,
        vec![backends::meter::CostMeter::new("search", Some(1.0))],
    ));
    let s = search(metered, one_island(6), 10, 1);
    let (state, stop) = rt().block_on(async {
        let mut st = s.start().await;
        let stop = s
            .run(&mut st, &mut |_| Ok(()), &|_| {})
            .await
            .expect("search");
        (st, stop)
    });
    assert_eq!(stop, Stop::Cost);
    // 0.4 + 0.4 + 0.4 passes the ceiling after the third call; the fourth is refused.
    assert_eq!(state.tree.children(), 3);
    let spent: f64 = state.tree.nodes.iter().map(|n| n.cost_usd).sum();
    assert!((spent - 1.2).abs() < 1e-9, "{spent}");
}

#[test]
fn without_text_feedback_prompts_and_requests_carry_no_feedback() {
    let b = Scripted::new(|_, i| Ok(program(&format!("walk(plan, {})\n", i + 1))));
    let s = Settings {
        text_feedback: false,
        ..one_island(7)
    };
    let (state, _) = grow(&search(b.clone(), s, 4, 1), None);
    assert!(state.tree.nodes.iter().all(|n| !n.feedback.is_empty()));
    for r in b.requests() {
        let text = &r.messages[0].content;
        assert!(!text.contains("Evaluator feedback"), "{text}");
        if let Purpose::Propose {
            parent_feedback, ..
        } = &r.purpose
        {
            assert!(parent_feedback.is_empty());
        }
    }
    // Single call: every proposal a full rewrite of the root.
    let b = Scripted::new(|_, i| Ok(program(&format!("walk(plan, {})\n", i + 1))));
    let s = Settings {
        single_call: true,
        ..Settings::default()
    };
    let (state, _) = grow(&search(b, s, 4, 1), None);
    for n in state.tree.nodes.iter().filter(|n| n.parent.is_some()) {
        assert_eq!(n.mutation, tree::Mutation::Full);
        assert!(state.tree.nodes[n.parent.unwrap()].mutation == tree::Mutation::Root);
    }
}

#[test]
fn a_resample_that_gives_no_program_keeps_the_rejected_candidate() {
    // Node 1 gets the long plan; node 2's first reply copies it (rejected), and every
    // resample after that is prose.
    let b = Scripted::new(|r, _| {
        if r.tag.starts_with("2.a0.") || r.tag.starts_with("1.") {
            Ok(program(LONG))
        } else {
            Ok("Let me think about the plan again.".into())
        }
    });
    let (state, _) = grow(&search(b, one_island(8), 2, 1), None);
    let second = &state.tree.nodes[2];
    assert_eq!(edit::evolve_block(&second.program), LONG);
    // One proposal, then a retry and two resamples of prose (6 calls).
    assert_eq!(second.calls, 7, "{:?}", second.notes);
    assert!(
        second
            .notes
            .iter()
            .any(|n| n.contains("the rejected candidate kept")),
        "{:?}",
        second.notes
    );
    assert!(second.band != crate::scoring::Band::Program);
}

#[test]
fn repeats_spend_no_budget_and_a_backend_that_runs_dry_stops_the_search() {
    // The three proposals of the first batch (the budget caps it), all from the root, give
    // the same program; later slots give programs of their own.
    let b = Scripted::new(|r, _| {
        let slot = slot(r);
        Ok(match r.purpose {
            Purpose::Judge => "NOVEL".into(),
            _ if slot <= 3 => program(LONG),
            _ => program(&format!("walk(plan, {slot})\n")),
        })
    });
    let s = Settings {
        batch: 4,
        ..one_island(11)
    };
    let (state, _) = grow(&search(b, s, 3, 2), None);
    let t = &state.tree;
    // The first batch evaluates one program and repeats it twice; the second batch is two
    // proposals, the budget's remainder.
    assert_eq!((t.children(), t.evaluated()), (5, 3));
    for n in &t.nodes[2..4] {
        assert_eq!(n.repeat_of, Some(1), "{:?}", n.notes);
        assert!(!n.usable());
        assert!(
            n.notes
                .iter()
                .any(|x| x.contains("proposed in the same batch")),
            "{:?}",
            n.notes
        );
    }
    assert!(t.nodes[4..].iter().all(|n| n.repeat_of.is_none()));
    let sum = report::summary(&state);
    assert_eq!((sum.nodes, sum.repeats), (3, 2));
    assert_eq!(state.stop, Some(Stop::Nodes));
    let rows = report::rows(&state, "s");
    assert_eq!(rows[3].repeat_of, Some(1));

    // A backend with one program only: it is evaluated once, the rest are repeats that are
    // never parents, and the search stops after STALE_BATCHES batches of repeats.
    let dry = Scripted::new(|r, _| {
        Ok(match r.purpose {
            Purpose::Judge => "NOVEL".into(),
            _ => program(LONG),
        })
    });
    let (state, _) = grow(&search(dry, one_island(12), 10, 1), None);
    let t = &state.tree;
    assert_eq!(state.stop, Some(Stop::Exhausted));
    assert_eq!(t.evaluated(), 1);
    assert_eq!(t.children(), 1 + STALE_BATCHES as usize);
    assert!(t.nodes.iter().all(|n| n.parent.is_none_or(|p| p <= 1)));
}

#[test]
fn a_node_is_charged_its_own_evaluation_not_the_wait_for_a_worker() {
    // Every proposal a different program whose loop takes a while to run, four to a batch,
    // one worker: each child's evaluation waits for its batch-mates'. Run one at a time, the
    // evaluations sum to less than the search's time; charged the waits, to about 2.5 times
    // their own (1 + 2 + 3 + 4 evaluations' time for a batch of four).
    let b = Scripted::new(|r, i| match r.purpose {
        Purpose::Judge => Ok("NOVEL".into()),
        _ => Ok(program(&format!(
            "n = 0\nfor k in range({}):\n    n += k\nwalk(plan, 1)\n",
            300_000 + i
        ))),
    });
    let settings = Settings {
        batch: 4,
        ..one_island(4)
    };
    let (a, _) = grow(&search(b, settings, 8, 1), None);
    let children: Vec<_> = a
        .tree
        .evaluated_nodes()
        .filter(|n| n.parent.is_some())
        .collect();
    assert_eq!(children.len(), 8);
    assert!(
        children
            .iter()
            .all(|n| n.band != crate::scoring::Band::Program),
        "{}",
        children[0].feedback
    );
    let summed: f64 = children.iter().map(|n| n.clock.eval_s).sum();
    assert!(summed > 0.0);
    assert!(
        summed <= a.elapsed_s,
        "{summed} s of evaluation in a {} s search",
        a.elapsed_s
    );
}

/// The longest run of `c` in `s`.
fn longest_run(s: &str, c: char) -> usize {
    s.split(|x| x != c).map(str::len).max().unwrap_or(0)
}

#[test]
fn a_program_that_fails_with_huge_text_leaves_bounded_feedback_prompts_and_checkpoints() {
    // Issue 50: `fail("E" * 30000000)` gave 20 MB of feedback in every later prompt. 3 MB
    // here, a thousand times the cap, keeps the test fast.
    let b = Scripted::new(|_, i| {
        Ok(program(&format!(
            "walk(plan, {})\nfail(\"E\" * 3000000)\n",
            i + 1
        )))
    });
    let (state, saved) = grow(&search(b.clone(), one_island(3), 4, 1), None);
    assert_eq!(state.tree.evaluated(), 4);
    let cap = MAX_FEEDBACK_BYTES;
    for n in &state.tree.nodes {
        assert!(
            n.feedback.len() <= cap,
            "node {}: {} bytes",
            n.id,
            n.feedback.len()
        );
        assert!(n.notes.iter().all(|x| x.len() <= MAX_NOTE_BYTES));
    }
    let failed: Vec<_> = state.tree.evaluated_nodes().collect();
    assert!(
        failed
            .iter()
            .all(|n| n.feedback.contains("EEEE") && n.feedback.contains("more bytes cut]")),
        "the feedback keeps the start of the message and says it was cut"
    );
    // Every later prompt carries a parent's feedback, bounded.
    for r in b.requests() {
        for m in &r.messages {
            assert!(
                longest_run(&m.content, 'E') <= cap,
                "{} bytes",
                m.content.len()
            );
        }
        if let Purpose::Propose {
            parent_feedback, ..
        } = &r.purpose
        {
            assert!(parent_feedback.len() <= cap);
        }
    }
    // The checkpoint: programs (short here) and bounded text per node.
    let last = serde_json::to_string(saved.last().expect("saved")).expect("encodes");
    let per_node = cap + 4 * MAX_NOTE_BYTES + 64 * 1024;
    assert!(
        last.len() <= state.tree.nodes.len() * per_node,
        "{} bytes for {} nodes",
        last.len(),
        state.tree.nodes.len()
    );
}

#[test]
fn a_resume_against_another_backend_stage_scene_or_robot_is_refused_naming_both() {
    let (state, _) = grow(&search(builtin(), one_island(2), 2, 1), None);
    let t = task(PPP2);
    let origin = checkpoint::Origin::new("builtin", Stage::Rules, &t.scene);
    let state = State {
        origin: Some(origin.clone()),
        ..state
    };
    let path = std::path::Path::new("out/searches/s.json");
    let check = |o: &checkpoint::Origin| {
        checkpoint::check_resumable(path, &state, PPP2, &state.model, &state.settings, o)
    };
    assert_eq!(check(&origin), Ok(()));
    let e = check(&checkpoint::Origin {
        stage: Stage::Ik,
        ..origin.clone()
    })
    .unwrap_err();
    assert!(e.contains("--stage rules, this one ik"), "{e}");
    let e = check(&checkpoint::Origin {
        backend: "record:r.jsonl".into(),
        ..origin.clone()
    })
    .unwrap_err();
    assert!(
        e.contains("--backend builtin, this one record:r.jsonl"),
        "{e}"
    );
    // The scene file edited between the kill and the resume: one object moved 1 cm.
    let mut moved = t.scene.clone();
    moved.objects[1].xyz[0] += 0.01;
    let e = check(&checkpoint::Origin::new("builtin", Stage::Rules, &moved)).unwrap_err();
    assert!(e.contains("the scene of") && e.contains("changed"), "{e}");
    // The same scene read from another path is the same scene.
    let mut elsewhere = t.scene.clone();
    elsewhere.source = "/elsewhere/parkour_pick_place_2.toml".into();
    assert_eq!(
        check(&checkpoint::Origin::new(
            "builtin",
            Stage::Rules,
            &elsewhere
        )),
        Ok(())
    );
    let e = check(&checkpoint::Origin {
        robot: "0".repeat(64),
        ..origin.clone()
    })
    .unwrap_err();
    assert!(e.contains("robot model changed"), "{e}");
    // A state written before origins were recorded resumes as it did.
    let old = State {
        origin: None,
        ..state.clone()
    };
    assert_eq!(
        checkpoint::check_resumable(path, &old, PPP2, &old.model, &old.settings, &origin),
        Ok(())
    );
}
