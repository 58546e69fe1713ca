//! Cross-check against Pinocchio (pip `pin`), run by `robots/tests/pinocchio_check.py`.
//!
//! `.ci/run` installs `pin` and sets MOTIONDISCO_REQUIRE_PIN=1, so in CI a missing Pinocchio is a
//! failure; on a machine without it these tests say so on stderr and pass.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use robots::{Model, ReferenceFrame, g1};
use serde_json::{Value, json};

use crate::support::{Eval, max_diff_rows, random_pairs};

const TOL: f64 = 1e-9;

fn python() -> String {
    std::env::var("MOTIONDISCO_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Whether Pinocchio can be imported; panics when it is required and absent.
fn pinocchio_available() -> bool {
    let ok = Command::new(python())
        .args(["-c", "import pinocchio"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var("MOTIONDISCO_REQUIRE_PIN").as_deref() != Ok("1"),
            "MOTIONDISCO_REQUIRE_PIN=1 but `{} -c 'import pinocchio'` fails: pip install pin",
            python()
        );
        skipped("Pinocchio is not installed (pip install pin)");
    }
    ok
}

/// Says on the terminal why a test passes without checking anything: `eprintln!` would be
/// captured, and a passing test's captured output is never shown.
fn skipped(why: &str) {
    let _ = writeln!(std::io::stderr(), "skipped: {why}");
}

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Where the official G1 files are (CI has ../shared beside the clone). Missing, the tests
/// that need them fail where they are required (MOTIONDISCO_REQUIRE_SHARED=1, which
/// `.ci/run` sets, or `CI`), and elsewhere pass saying so on the terminal.
fn reference_urdf() -> Option<PathBuf> {
    let dir = std::env::var_os("MOTIONDISCO_G1_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest().join("../../shared/reference/g1"));
    let p = dir.join("g1_29dof_rev_1_0.urdf");
    if p.exists() {
        return Some(p);
    }
    let required = std::env::var("MOTIONDISCO_REQUIRE_SHARED").as_deref() == Ok("1")
        || std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
    assert!(
        !required,
        "the official G1 URDF {} is missing, and CI requires it (../shared/reference/g1 \
         beside the clone, or MOTIONDISCO_G1_REFERENCE)",
        p.display()
    );
    skipped(&format!(
        "the official G1 URDF {} is missing (set MOTIONDISCO_G1_REFERENCE to its directory)",
        p.display()
    ));
    None
}

fn run_pinocchio(urdf: &Path, model: &Model, pairs: &[(Vec<f64>, Vec<f64>)]) -> Value {
    let request = json!({
        "urdf": urdf,
        "joint_names": model.joint_names,
        "frames": model.frames.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(),
        "configs": pairs.iter().map(|p| &p.0).collect::<Vec<_>>(),
        "tangents": pairs.iter().map(|p| &p.1).collect::<Vec<_>>(),
    });
    let mut child = Command::new(python())
        .arg(manifest().join("tests/pinocchio_check.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(request.to_string().as_bytes())
        .expect("request written");
    let out = child.wait_with_output().expect("python finishes");
    assert!(
        out.status.success(),
        "pinocchio_check.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("pinocchio_check.py prints JSON")
}

fn configurations(model: &Model) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut pairs = random_pairs(model, 0x5eed_0003, 24);
    let zero = vec![0.1; model.nv];
    pairs.push((robots::config::neutral(model), zero.clone()));
    pairs.push((robots::config::nominal(model), zero));
    pairs
}

/// Compares every quantity for `model` against Pinocchio's reading of `urdf`; returns the worst
/// difference per quantity.
fn compare(model: &Model, urdf: &Path) -> Vec<(&'static str, f64)> {
    let pairs = configurations(model);
    let reply = run_pinocchio(urdf, model, &pairs);
    assert!(
        (reply["mass"].as_f64().expect("mass") - model.total_mass).abs() < TOL,
        "total mass"
    );
    assert_eq!(
        (reply["nq"].as_u64(), reply["nv"].as_u64()),
        (Some(model.nq as u64), Some(model.nv as u64))
    );
    let mut worst = [
        ("link position", 0.0f64),
        ("link rotation", 0.0),
        ("jacobian world", 0.0),
        ("jacobian local-world-aligned", 0.0),
        ("jacobian local", 0.0),
        ("com", 0.0),
        ("com jacobian", 0.0),
        ("centroidal map", 0.0),
        ("integrate", 0.0),
        ("centroidal momentum dh/dq", 0.0),
        ("dIntegrate base blocks", 0.0),
        ("dDifference base blocks", 0.0),
    ];
    let mut ev = Eval::new(model);
    let nv = model.nv;
    for ((q, v), r) in pairs
        .iter()
        .zip(reply["configs"].as_array().expect("configs"))
    {
        ev.at(model, q);
        for (f, frame) in model.frames.iter().enumerate() {
            let p = &r["frames"][&frame.name];
            let pose = ev.data.frame(f);
            for k in 0..3 {
                worst[0].1 = worst[0]
                    .1
                    .max((p["pos"][k].as_f64().expect("pos") - pose.trans[k]).abs());
            }
            worst[1].1 = worst[1]
                .1
                .max(max_diff_rows(&p["rot"], &|i, j| pose.rot[(i, j)], 3, 3));
            for (slot, key, rf) in [
                (2, "jac_world", ReferenceFrame::World),
                (3, "jac_lwa", ReferenceFrame::LocalWorldAligned),
                (4, "jac_local", ReferenceFrame::Local),
            ] {
                let j = ev.frame_jacobian(model, f, rf);
                worst[slot].1 = worst[slot]
                    .1
                    .max(max_diff_rows(&p[key], &|a, b| j[(a, b)], 6, nv));
            }
        }
        for k in 0..3 {
            worst[5].1 = worst[5]
                .1
                .max((r["com"][k].as_f64().expect("com") - ev.com.com[k]).abs());
        }
        worst[6].1 = worst[6].1.max(max_diff_rows(
            &r["jcom"],
            &|a, b| ev.com.jacobian[(a, b)],
            3,
            nv,
        ));
        worst[7].1 = worst[7]
            .1
            .max(max_diff_rows(&r["ag"], &|a, b| ev.cen.map[(a, b)], 6, nv));
        let mut next = vec![0.0; model.nq];
        robots::config::integrate(model, q, v, &mut next);
        // A quaternion and its negative are the same rotation: align signs before comparing.
        let theirs: Vec<f64> = r["integrate"]
            .as_array()
            .expect("integrate")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        let s = if (3..7).map(|i| theirs[i] * next[i]).sum::<f64>() < 0.0 {
            -1.0
        } else {
            1.0
        };
        for i in 0..model.nq {
            let t = if (3..7).contains(&i) {
                s * theirs[i]
            } else {
                theirs[i]
            };
            worst[8].1 = worst[8].1.max((t - next[i]).abs());
        }
        robots::centroidal_momentum_derivative(model, &ev.data, &mut ev.cen, v);
        worst[9].1 = worst[9].1.max(max_diff_rows(
            &r["dh_dq"],
            &|a, b| ev.cen.dh_dq[(a, b)],
            6,
            nv,
        ));
        let (dq, dv) = robots::config::integrate_base_jacobians(v);
        for (key, m) in [("dintegrate_q", dq), ("dintegrate_v", dv)] {
            worst[10].1 = worst[10]
                .1
                .max(max_diff_rows(&r[key], &|a, b| m[(a, b)], 6, 6));
        }
        // Pinocchio differences from q to its own q ⊕ v, which is ours up to rounding.
        let (d0, d1) = robots::config::difference_base_jacobians(q, &next);
        for (key, m) in [("ddifference_0", d0), ("ddifference_1", d1)] {
            worst[11].1 = worst[11]
                .1
                .max(max_diff_rows(&r[key], &|a, b| m[(a, b)], 6, 6));
        }
    }
    eprintln!(
        "worst differences vs Pinocchio ({} configurations, {} frames):",
        pairs.len(),
        model.frames.len()
    );
    for (name, w) in &worst {
        eprintln!("  {name:<30} {w:.2e}");
    }
    for (name, w) in &worst {
        assert!(*w < TOL, "{name} differs from Pinocchio by {w:e}");
    }
    worst.to_vec()
}

#[test]
fn project_model_matches_pinocchio() {
    if !pinocchio_available() {
        return;
    }
    compare(&g1::model(), &manifest().join("g1/g1_29dof.urdf"));
}

/// Pinocchio reading the official URDF agrees with our model of our file: the project's file
/// carries the published kinematics and inertias.
#[test]
fn project_model_matches_the_official_urdf_through_pinocchio() {
    let Some(official) = reference_urdf() else {
        return;
    };
    if !pinocchio_available() {
        return;
    }
    compare(&g1::model(), &official);
}

/// Our loader reading the official URDF gives the same tree as our file (meshes aside).
#[test]
fn official_urdf_loads_into_the_same_model() {
    let Some(official) = reference_urdf() else {
        return;
    };
    let theirs = robots::from_urdf_str(
        &std::fs::read_to_string(&official).expect("readable"),
        "official",
        None,
    )
    .expect("the official URDF loads");
    let ours = g1::model();
    assert_eq!(theirs.joint_names, ours.joint_names);
    assert_eq!(theirs.body_parent, ours.body_parent);
    assert_eq!(
        theirs.frames.iter().map(|f| &f.name).collect::<Vec<_>>(),
        ours.frames.iter().map(|f| &f.name).collect::<Vec<_>>()
    );
    assert!(
        theirs.warnings.iter().all(|w| w.contains("mesh collider")),
        "{:?}",
        theirs.warnings
    );
    assert!(
        !theirs.warnings.is_empty(),
        "the official file's mesh colliders are reported as skipped"
    );
    for j in 0..ours.njoints() {
        assert_eq!(
            (
                theirs.lower[j],
                theirs.upper[j],
                theirs.effort_limit[j],
                theirs.velocity_limit[j]
            ),
            (
                ours.lower[j],
                ours.upper[j],
                ours.effort_limit[j],
                ours.velocity_limit[j]
            ),
            "{}",
            ours.joint_names[j]
        );
        assert_eq!(
            theirs.joint_placement[j], ours.joint_placement[j],
            "{}",
            ours.joint_names[j]
        );
    }
    for b in 0..ours.nbodies() {
        let (a, o) = (&theirs.body_inertia[b], &ours.body_inertia[b]);
        assert!(
            (a.mass - o.mass).abs() < 1e-12
                && (a.com - o.com).norm() < 1e-12
                && (a.rot - o.rot).abs().max() < 1e-12,
            "{}",
            ours.body_name[b]
        );
    }
}
