//! The HTTP backends, record/replay, cost ceilings and plugins against a loopback server.

mod plugin_build;
mod server;

use std::sync::Arc;
use std::time::{Duration, Instant};

use backends::http::{Api, HttpBackend, HttpSettings, Pricing, RetrySettings, Secret};
use backends::meter::{CostMeter, Metered};
use backends::replay::{Recorder, Replay};
use backends::{Backend, Error, Message, Purpose, Request};
use plugin_build::build_example_plugin;
use server::{Fault, Server};

const KEY: &str = "sk-test-DO-NOT-LEAK-1234";

fn request(text: &str, tag: &str) -> Request {
    Request {
        system: "You write contact plans.".into(),
        messages: vec![Message::user(text)],
        max_tokens: 512,
        temperature: 0.8,
        tag: tag.into(),
        task: "parkour_pick_place_2/default/place_box_on_table".into(),
        purpose: Purpose::Other,
        seed: 42,
    }
}

fn fast_retries() -> RetrySettings {
    RetrySettings {
        max_retries: 8,
        timeout: Duration::from_millis(400),
        base_delay: Duration::from_millis(2),
        max_delay: Duration::from_millis(20),
        retry_after_max: Duration::from_secs(5),
        deadline: None,
    }
}

fn backend(api: Api, server: &Server, retry: RetrySettings) -> HttpBackend {
    let base_url = match api {
        Api::Anthropic => server.url(),
        Api::OpenAi => format!("{}/v1", server.url()),
    };
    HttpBackend::new(HttpSettings {
        api,
        base_url: Some(base_url),
        model: "test-model".into(),
        embed_model: Some("test-embed".into()),
        key: Some(Secret::new(KEY)),
        retry,
        pricing: Some(Pricing {
            input_per_mtok: 10.0,
            output_per_mtok: 50.0,
        }),
    })
    .unwrap()
}

#[tokio::test]
async fn anthropic_speaks_the_messages_api_under_a_base_url_without_v1() {
    let s = Server::start().await;
    let b = backend(Api::Anthropic, &s, fast_retries());
    let r = b.complete(&request("plan it", "n1")).await.unwrap();
    assert_eq!(r.text, "echo: plan it");
    assert_eq!((r.usage.input_tokens, r.usage.output_tokens), (100, 20));
    // 100 × $10/Mtok + 20 × $50/Mtok.
    assert!((r.cost_usd - 0.002).abs() < 1e-12, "{}", r.cost_usd);
    let seen = s.seen();
    assert_eq!(seen.len(), 1);
    assert_eq!(seen[0].path, "/v1/messages");
    assert_eq!(seen[0].header("x-api-key"), Some(KEY));
    assert_eq!(seen[0].header("anthropic-version"), Some("2023-06-01"));
    assert_eq!(seen[0].body["system"], "You write contact plans.");
    assert_eq!(seen[0].body["messages"][0]["role"], "user");
    assert_eq!(seen[0].body["model"], "test-model");
    // No embeddings in the Messages API.
    let e = b.embed(&["x".to_string()]).await.unwrap_err();
    assert!(matches!(e, Error::Unsupported(_)), "{e}");
}

#[tokio::test]
async fn openai_speaks_chat_completions_and_embeddings_under_a_base_url_with_v1() {
    let s = Server::start().await;
    let b = backend(Api::OpenAi, &s, fast_retries());
    let r = b.complete(&request("plan it", "n1")).await.unwrap();
    assert_eq!(r.text, "echo: plan it");
    assert_eq!(r.usage.output_tokens, 20);
    let e = b
        .embed(&["ab".to_string(), "abcd".to_string()])
        .await
        .unwrap();
    assert_eq!(e, vec![vec![2.0, 1.0, 0.0], vec![4.0, 1.0, 0.0]]);
    let seen = s.seen();
    assert_eq!(seen[0].path, "/v1/chat/completions");
    assert_eq!(
        seen[0].header("authorization"),
        Some(format!("Bearer {KEY}").as_str())
    );
    assert_eq!(seen[0].body["messages"][0]["role"], "system");
    assert_eq!(seen[0].body["seed"], 42);
    assert_eq!(seen[1].path, "/v1/embeddings");
    assert_eq!(seen[1].body["model"], "test-embed");
}

#[tokio::test]
async fn every_fault_is_retried_counted_and_survived() {
    let s = Server::start().await;
    let b = backend(Api::OpenAi, &s, fast_retries());
    s.inject([
        Fault::Status(429, Some(0.3)),
        Fault::Status(500, None),
        Fault::Status(529, None),
        Fault::Slow(Duration::from_millis(900)),
        Fault::Truncated,
        Fault::NotJson,
        Fault::WrongShape,
    ]);
    let t0 = Instant::now();
    let r = b.complete(&request("after the storm", "n2")).await.unwrap();
    assert_eq!(r.text, "echo: after the storm");
    assert_eq!(r.retries, 7);
    // The 429's retry-after (0.3 s) was waited out, not the 2 ms backoff.
    assert!(t0.elapsed() >= Duration::from_millis(300));
    let st = b.stats();
    assert_eq!(
        (
            st.rate_limited,
            st.server_errors,
            st.overloaded,
            st.timeouts,
            st.malformed
        ),
        (1, 1, 1, 1, 3),
        "{st:?}"
    );
    assert_eq!((st.calls, st.ok, st.failed, st.retries), (1, 1, 0, 7));
    assert_eq!(s.seen().len(), 8);
    // The same faults through the Anthropic format.
    let a = backend(Api::Anthropic, &s, fast_retries());
    s.inject([
        Fault::Status(529, None),
        Fault::Truncated,
        Fault::WrongShape,
    ]);
    assert_eq!(a.complete(&request("x", "n3")).await.unwrap().retries, 3);
    assert_eq!(a.stats().overloaded, 1);
    assert_eq!(a.stats().malformed, 2);
}

/// A hang guard, not a speed target: each guarded call would otherwise wait 30 s or more
/// (or read a body for as long as the server sends one).
const HANG_GUARD: Duration = Duration::from_secs(20);

async fn guarded<T>(what: &str, f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(HANG_GUARD, f)
        .await
        .unwrap_or_else(|_| panic!("{what}: still waiting after {HANG_GUARD:?}"))
}

#[tokio::test]
async fn a_retry_after_too_large_for_a_duration_is_clamped_not_a_panic() {
    let s = Server::start().await;
    let retry = RetrySettings {
        retry_after_max: Duration::from_millis(50),
        ..fast_retries()
    };
    let b = backend(Api::Anthropic, &s, retry);
    // 1e20 s overflows `Duration` (u64 seconds); each is waited as the 50 ms cap.
    s.inject([
        Fault::Status(429, Some(1e20)),
        Fault::Header(503, "retry-after", "1e308".into()),
        Fault::Header(429, "retry-after-ms", "1e30".into()),
    ]);
    let r = guarded(
        "clamped waits",
        b.complete(&request("after the flood", "n1")),
    )
    .await
    .unwrap();
    assert_eq!((r.text.as_str(), r.retries), ("echo: after the flood", 3));
    assert_eq!(b.stats().rate_limited, 2);
}

#[tokio::test]
async fn every_wait_counts_against_the_deadline() {
    let s = Server::start().await;
    let in_300_ms = || RetrySettings {
        retry_after_max: Duration::from_secs(300),
        deadline: Some(Instant::now() + Duration::from_millis(300)),
        ..fast_retries()
    };
    let date = httpdate::fmt_http_date(std::time::SystemTime::now() + Duration::from_secs(60));
    // A retry-after in seconds, one as an HTTP date, a long backoff, an attempt that would
    // outlast the deadline: each ends the call at once or at the deadline, never after.
    let cases: Vec<(Fault, RetrySettings)> = vec![
        (Fault::Status(429, Some(30.0)), in_300_ms()),
        (Fault::Header(503, "retry-after", date), in_300_ms()),
        (
            Fault::Status(500, None),
            RetrySettings {
                base_delay: Duration::from_secs(30),
                max_delay: Duration::from_secs(30),
                ..in_300_ms()
            },
        ),
        (
            Fault::Slow(Duration::from_secs(30)),
            RetrySettings {
                timeout: Duration::from_secs(60),
                ..in_300_ms()
            },
        ),
    ];
    for (fault, retry) in cases {
        let what = format!("{fault:?}");
        let b = backend(Api::OpenAi, &s, retry);
        s.inject([fault]);
        let e = guarded(&what, b.complete(&request("late", "n1")))
            .await
            .unwrap_err();
        assert!(matches!(e, Error::Deadline { .. }), "{what}: {e}");
        assert!(e.to_string().contains("wall-time"), "{e}");
        // Past the deadline no request is sent at all.
        let n = s.seen().len();
        tokio::time::sleep(Duration::from_millis(350)).await;
        let e = b.complete(&request("later", "n2")).await.unwrap_err();
        assert!(matches!(e, Error::Deadline { .. }), "{what}: {e}");
        assert_eq!(s.seen().len(), n, "{what}");
    }
}

#[tokio::test]
async fn a_body_over_the_cap_is_refused_not_buffered() {
    let s = Server::start().await;
    let b = backend(Api::OpenAi, &s, fast_retries());
    // Six times the cap: without one the client read all of it (a 500 MB body took 2.1 GB).
    let bytes = 6 * backends::http::MAX_BODY_BYTES;
    for (k, declared) in [true, false].into_iter().enumerate() {
        s.inject([Fault::Huge { bytes, declared }]);
        let before = s.huge_bytes_sent();
        let e = guarded("huge body", b.complete(&request("big", "n1")))
            .await
            .unwrap_err();
        let Error::Malformed { reason, .. } = &e else {
            panic!("{e}")
        };
        assert!(reason.contains("capped at 8388608 bytes"), "{reason}");
        // Not retried: the same server would send the same body again.
        assert_eq!(s.seen().len(), k + 1);
        // The client hung up: what was sent is the cap plus what the loopback socket buffers
        // held (a few MB), well under the whole body; with a declared length nothing past
        // the buffers is read at all.
        let sent = s.huge_bytes_sent() - before;
        assert!(
            sent < bytes / 2,
            "declared {declared}: {sent} of {bytes} bytes sent"
        );
    }
    // A reply under the cap still goes through.
    assert_eq!(
        b.complete(&request("small", "n2")).await.unwrap().text,
        "echo: small"
    );
}

#[tokio::test]
async fn the_key_goes_to_no_other_host_and_no_error_text_carries_it() {
    let s = Server::start().await;
    let other = Server::start().await;
    // Another host name for the same machine: a redirect there leaves the configured host.
    let elsewhere = other.url().replace("127.0.0.1", "localhost");
    for api in [Api::Anthropic, Api::OpenAi] {
        let b = backend(api, &s, fast_retries());
        let path = match api {
            Api::Anthropic => "/v1/messages",
            Api::OpenAi => "/v1/chat/completions",
        };
        s.inject([Fault::Header(307, "location", format!("{elsewhere}{path}"))]);
        let e = b.complete(&request("go", "n1")).await.unwrap_err();
        assert!(
            e.to_string()
                .contains("not followed: the key is sent only to"),
            "{e}"
        );
        // Within the host a redirect is followed, key and all.
        s.inject([Fault::Header(308, "location", format!("{}{path}", s.url()))]);
        assert_eq!(
            b.complete(&request("here", "n2")).await.unwrap().text,
            "echo: here"
        );
        // A server that echoes the request's headers into its error body.
        s.inject([Fault::Echo(401)]);
        let e = b.complete(&request("who", "n3")).await.unwrap_err();
        assert!(matches!(e, Error::Refused { status: 401, .. }), "{e}");
        assert!(e.is_bad_input(), "{e}");
        let text = format!("{e} {e:?}");
        assert!(!text.contains(KEY) && text.contains("[redacted]"), "{text}");
        s.inject(vec![Fault::Echo(500); 9]);
        let e = b.complete(&request("who", "n4")).await.unwrap_err();
        assert!(matches!(e, Error::Status { status: 500, .. }), "{e}");
        let text = format!("{e} {e:?}");
        assert!(!text.contains(KEY) && text.contains("[redacted]"), "{text}");
    }
    assert!(other.seen().is_empty(), "{:?}", other.seen());
}

#[tokio::test]
async fn client_errors_are_not_retried_and_exhausted_retries_fail_counted() {
    let s = Server::start().await;
    let b = backend(Api::Anthropic, &s, fast_retries());
    s.inject([Fault::Status(400, None)]);
    let e = b.complete(&request("bad", "n1")).await.unwrap_err();
    assert!(matches!(e, Error::Status { status: 400, .. }), "{e}");
    assert_eq!(s.seen().len(), 1);
    let few = RetrySettings {
        max_retries: 2,
        ..fast_retries()
    };
    let b = backend(Api::Anthropic, &s, few);
    s.inject([
        Fault::Status(503, None),
        Fault::Status(503, None),
        Fault::Status(503, None),
    ]);
    let e = b.complete(&request("down", "n2")).await.unwrap_err();
    assert!(matches!(e, Error::Status { status: 503, .. }), "{e}");
    let st = b.stats();
    assert_eq!(
        (st.calls, st.failed, st.server_errors, st.retries),
        (1, 1, 3, 2)
    );
    // A server that is not there: a connection error, after the retries.
    let gone = HttpBackend::new(HttpSettings {
        api: Api::OpenAi,
        base_url: Some("http://127.0.0.1:9/v1".into()),
        model: "m".into(),
        embed_model: None,
        key: None,
        retry: RetrySettings {
            max_retries: 1,
            ..fast_retries()
        },
        pricing: None,
    })
    .unwrap();
    let e = gone.complete(&request("anyone?", "n3")).await.unwrap_err();
    assert!(matches!(e, Error::Connect { .. }), "{e}");
}

#[tokio::test]
async fn the_key_appears_in_no_error_debug_output_or_recording() {
    let s = Server::start().await;
    let b = Arc::new(backend(Api::Anthropic, &s, fast_retries()));
    let dir = std::env::temp_dir().join(format!("md-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("rec.jsonl");
    let rec = Recorder::open(b.clone(), &file).unwrap();
    rec.complete(&request("one", "n1")).await.unwrap();
    s.inject([Fault::Status(401, None)]);
    let e = rec.complete(&request("two", "n2")).await.unwrap_err();
    let texts = [
        e.to_string(),
        format!("{e:?}"),
        format!("{b:?}"),
        format!("{:?}", Secret::new(KEY)),
        std::fs::read_to_string(&file).unwrap(),
    ];
    for t in &texts {
        assert!(!t.contains(KEY), "key leaked into: {t}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn a_recording_replays_to_the_same_replies_offline_and_strictly() {
    let s = Server::start().await;
    let dir = std::env::temp_dir().join(format!("md-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("rec.jsonl");
    let live: Arc<dyn Backend> = Arc::new(backend(Api::OpenAi, &s, fast_retries()));
    let rec = Recorder::open(live, &file).unwrap();
    // The same prompt twice under two tags, a third prompt, and an embedding.
    let reqs = [
        request("same", "n1"),
        request("same", "n2"),
        request("other", "n3"),
    ];
    let mut recorded = Vec::new();
    for r in &reqs {
        recorded.push(rec.complete(r).await.unwrap());
    }
    let texts = vec!["evolve block".to_string()];
    let emb = rec.embed(&texts).await.unwrap();
    let live_calls = s.seen().len();

    let replay = Replay::open(&file, None).unwrap();
    assert_eq!(replay.model(), "test-model");
    // Out of order: replies follow the keys, not the file's order.
    for i in [2, 0, 1] {
        assert_eq!(replay.complete(&reqs[i]).await.unwrap(), recorded[i]);
    }
    assert_eq!(replay.embed(&texts).await.unwrap(), emb);
    assert_eq!(s.seen().len(), live_calls, "replay went to the network");
    // Strict: an unrecorded request, or a recorded one asked once too often, names its key.
    let e = replay
        .complete(&request("never said", "n9"))
        .await
        .unwrap_err();
    assert!(e.is_bad_input());
    let Error::ReplayMissing { key, what, .. } = &e else {
        panic!("{e}")
    };
    assert_eq!(key.len(), 64);
    assert!(what.contains("n9") && what.contains("never said"), "{what}");
    assert!(matches!(
        replay.complete(&reqs[0]).await,
        Err(Error::ReplayMissing { .. })
    ));
    // A line that is not a record is named with its line number.
    std::fs::write(dir.join("bad.jsonl"), "{\"kind\": \"complete\"}\n").unwrap();
    let e = Replay::open(&dir.join("bad.jsonl"), None).err().unwrap();
    assert!(e.to_string().contains("bad.jsonl:1:"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn cost_ceilings_stop_new_calls_per_search_and_per_sweep() {
    let s = Server::start().await;
    let live: Arc<dyn Backend> = Arc::new(backend(Api::OpenAi, &s, fast_retries()));
    // Each call costs $0.002; the sweep allows $0.005 over two searches, each $0.004.
    let sweep = CostMeter::new("sweep", Some(0.005));
    let a = Metered::new(
        live.clone(),
        vec![CostMeter::new("search", Some(0.004)), sweep.clone()],
    );
    let b = Metered::new(
        live,
        vec![CostMeter::new("search", Some(0.004)), sweep.clone()],
    );
    a.complete(&request("1", "a1")).await.unwrap();
    a.complete(&request("2", "a2")).await.unwrap();
    let e = a.complete(&request("3", "a3")).await.unwrap_err();
    assert!(
        matches!(&e, Error::CostCeiling { scope, .. } if scope == "search"),
        "{e}"
    );
    b.complete(&request("4", "b1")).await.unwrap();
    let e = b.complete(&request("5", "b2")).await.unwrap_err();
    assert!(
        matches!(&e, Error::CostCeiling { scope, .. } if scope == "sweep"),
        "{e}"
    );
    assert_eq!(s.seen().len(), 3);
    assert!((sweep.spent() - 0.006).abs() < 1e-12);
}

#[tokio::test]
async fn the_example_plugin_answers_through_the_c_abi() {
    let lib = build_example_plugin();
    let p = backends::plugin::Plugin::open(&lib, None).unwrap();
    assert_eq!(p.model(), "example-plugin/1");
    let mut r = request("mutate it", "n1");
    r.purpose = Purpose::Propose {
        mutation: "diff".into(),
        parent: "plan = get_initial_mode()\nreturn plan\n".into(),
        parent_score: 1.5,
        parent_feedback: "band ik".into(),
        other: None,
    };
    let reply = p.complete(&r).await.unwrap();
    assert_eq!(
        reply.text,
        "```python\nplan = get_initial_mode()\nreturn plan\n```\n"
    );
    assert_eq!(reply.model, "example-plugin/1");
    assert!(reply.usage.input_tokens > 0);
    let e = p.embed(&["abc".into(), "zz".into()]).await.unwrap();
    assert_eq!((e.len(), e[0].len()), (2, 26));
    assert!((e[1][25] - 1.0).abs() < 1e-6);
    // Concurrent calls share the library.
    let p = Arc::new(p);
    let calls: Vec<_> = (0..8)
        .map(|i| {
            let p = p.clone();
            let r = request(&format!("c{i}"), &format!("t{i}"));
            tokio::spawn(async move { p.complete(&r).await.map(|x| x.text) })
        })
        .collect();
    for c in calls {
        assert!(c.await.unwrap().unwrap().contains("walk(plan, 1)"));
    }
    assert_eq!(p.stats().ok, 9);
    // Not a plugin: a bad-input error naming the file.
    let e = backends::plugin::Plugin::open(std::path::Path::new("/etc/hostname"), None)
        .err()
        .unwrap();
    assert!(
        e.is_bad_input() && e.to_string().contains("/etc/hostname"),
        "{e}"
    );
}

/// A plugin host in a shell script, speaking the host protocol: it answers `model`, dies of a
/// segfault on a request that says CRASH-NOW, reports a negative cost on one that says
/// REFUND-ME, an enormous token count on one that says HUGE-TOKENS, and answers the rest
/// (words no other part of a request holds).
fn scripted_host() -> backends::plugin::Host {
    let script = r#"echo '{"host":"ready"}'
while read -r l; do
  case "$l" in
    *'"op":"model"'*) echo '{"model":"sh-host"}';;
    *CRASH-NOW*) kill -SEGV $$;;
    *REFUND-ME*) echo '{"text":"ok","cost_usd":-5.0}';;
    *HUGE-TOKENS*) echo '{"text":"ok","input_tokens":18446744073709551615,"output_tokens":18446744073709551615}';;
    *) echo '{"text":"ok","cost_usd":0.5}';;
  esac
done"#;
    backends::plugin::Host {
        program: "/bin/sh".into(),
        // `sh -c SCRIPT NAME LIB`: the library's path arrives as $1, unused here.
        args: vec!["-c".into(), script.into(), "host".into()],
    }
}

#[tokio::test]
async fn a_crashing_plugin_fails_one_call_and_the_next_gets_a_new_host() {
    let host = scripted_host();
    let p = backends::plugin::Plugin::open(std::path::Path::new("any.so"), Some(&host)).unwrap();
    assert_eq!(p.model(), "sh-host");
    assert_eq!(
        p.complete(&request("hello", "n1")).await.unwrap().cost_usd,
        0.5
    );
    // In this process the segfault ended the whole run; in a host it is one failed call.
    let e = p.complete(&request("CRASH-NOW", "n2")).await.unwrap_err();
    assert!(matches!(e, Error::Plugin { .. }), "{e}");
    assert!(e.to_string().contains("killed by signal 11"), "{e}");
    assert_eq!(
        p.complete(&request("again", "n3")).await.unwrap().text,
        "ok"
    );
    // A negative cost would lower the spent total under --max-cost: refused.
    let e = p.complete(&request("REFUND-ME", "n4")).await.unwrap_err();
    assert!(e.to_string().contains("cost_usd -5 is not a cost"), "{e}");
    // Token totals saturate: two replies of u64::MAX tokens do not wrap to almost nothing.
    for tag in ["n5", "n6"] {
        p.complete(&request("HUGE-TOKENS", tag)).await.unwrap();
    }
    let s = p.stats();
    assert_eq!((s.input_tokens, s.output_tokens), (u64::MAX, u64::MAX));
    assert_eq!((s.ok, s.failed), (4, 2));
}

#[tokio::test]
async fn a_host_that_cannot_load_the_library_is_bad_input_naming_it() {
    let lib = std::path::Path::new("/etc/hostname");
    // The host's own refusal (as `serve` words it), passed on.
    let host = backends::plugin::Host {
        program: "/bin/sh".into(),
        args: vec![
            "-c".into(),
            r#"echo "{\"error\": \"cannot load $1\"}"; exit 2"#.into(),
            "host".into(),
        ],
    };
    let e = backends::plugin::Plugin::open(lib, Some(&host))
        .err()
        .unwrap();
    assert!(e.is_bad_input(), "{e}");
    assert!(e.to_string().contains("cannot load /etc/hostname"), "{e}");
    // A host program that does not exist.
    let none = backends::plugin::Host {
        program: "/no/such/host".into(),
        args: vec![],
    };
    let e = backends::plugin::Plugin::open(lib, Some(&none))
        .err()
        .unwrap();
    assert!(e.to_string().contains("/no/such/host"), "{e}");
}
