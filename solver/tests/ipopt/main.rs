//! The IPOPT comparison's problem, checked end to end on a short CoM shift: the SQP solves it,
//! `bench/ipopt_com_shift.py` rebuilds it in CasADi from the SQP's JSON, and the test asserts
//! that both formulations agree (kinematics, objective and violation at the SQP's solution)
//! and that IPOPT, from the same warm start, reaches the SQP's objective.
//!
//! `.ci/run` installs `casadi` and sets MOTIONDISCO_REQUIRE_CASADI=1, so in CI a missing
//! CasADi is a failure; on a machine without it the test says so on stderr and passes.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use serde_json::Value;
use solver::com_shift::{Problem, Settings, document, solve};

fn python() -> String {
    std::env::var("MOTIONDISCO_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn casadi_available() -> bool {
    let ok = Command::new(python())
        .args(["-c", "import casadi, numpy"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var("MOTIONDISCO_REQUIRE_CASADI").as_deref() != Ok("1"),
            "MOTIONDISCO_REQUIRE_CASADI=1 but `{} -c 'import casadi, numpy'` fails: pip install casadi numpy",
            python()
        );
        // Straight to the terminal: `eprintln!` is captured, and a passing test's output
        // is never shown.
        let _ = writeln!(
            std::io::stderr(),
            "skipped: CasADi is not installed (pip install casadi numpy)"
        );
    }
    ok
}

#[test]
fn ipopt_solves_the_same_com_shift_to_the_same_objective() {
    if !casadi_available() {
        return;
    }
    let model = robots::g1::model();
    let settings = Settings {
        intervals: 6,
        dt: 0.1,
        ..Settings::default()
    };
    let p = Problem::new(&model, settings).expect("the G1 has both soles");
    let out = solve(&p);
    assert_eq!(out.status, solver::sqp::Status::Feasible, "{:?}", out.info);
    let dir = std::env::temp_dir().join(format!("motiondisco-ipopt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (problem, summary) = (dir.join("problem.json"), dir.join("summary.json"));
    std::fs::write(&problem, document(&p, &out).to_string()).expect("write the problem");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bench/ipopt_com_shift.py");
    let run = Command::new(python())
        .arg(&script)
        .arg("--json")
        .arg(&problem)
        .arg("--summary")
        .arg(&summary)
        .output()
        .expect("run python");
    let text = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{}\n{}",
        text,
        String::from_utf8_lossy(&run.stderr)
    );
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    let f = |a: &str, b: &str| s[a][b].as_f64().unwrap_or(f64::NAN);
    assert!(s["knot_error"].as_f64().unwrap_or(1.0) < 1e-9, "{text}");
    let ours = f("sqp", "objective");
    assert!(
        (f("sqp", "objective_casadi") - ours).abs() <= 1e-9 * ours,
        "{text}"
    );
    assert!(
        (f("sqp", "violation_casadi") - f("sqp", "violation")).abs() < 1e-9,
        "{text}"
    );
    assert!(f("sqp", "violation") < 1e-6, "{text}");
    assert!(f("ipopt", "violation") < 1e-6, "{text}");
    // The same optimum: within the 1e-4 either way.
    let gap = (ours - f("ipopt", "objective")) / f("ipopt", "objective");
    assert!(gap.abs() <= 1e-4, "objective gap {gap:.2e}\n{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
