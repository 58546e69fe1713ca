//! Kinematics benchmark: ns per call for the G1, and the same calls through Pinocchio's Python
//! bindings (pip `pin`) when installed. Run with `cargo bench -p robots`.
//!
//! Targets: FK <= 1 µs, FK + all Jacobians <= 2 µs.

use std::hint::black_box;
use std::process::Command;
use std::time::Instant;

use nalgebra::Matrix6xX;
use robots::{CenterOfMass, Centroidal, Data, Jacobians, ReferenceFrame, g1};

/// Seeded configurations (SplitMix64) so every run times the same work.
fn configurations(model: &robots::Model, n: usize) -> Vec<Vec<f64>> {
    let mut state = 0x00be_7c40u64;
    let mut uniform = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let mut q = vec![0.0; model.nq];
            robots::config::random(model, &mut uniform, &mut q);
            q
        })
        .collect()
}

/// Mean ns per call of `f`, the best of 30 rounds of `iters` calls: short rounds, so that the
/// best one falls in a quiet stretch of a shared machine.
fn time(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..30 {
        let t0 = Instant::now();
        for i in 0..iters {
            f(i);
        }
        best = best.min(t0.elapsed().as_nanos() as f64 / iters as f64);
    }
    best
}

fn main() {
    let model = g1::model();
    let qs = configurations(&model, 64);
    let mut data = Data::new(&model);
    let mut jac = Jacobians::new(&model);
    let mut com = CenterOfMass::new(&model);
    let mut cen = Centroidal::new(&model);
    let mut out = Matrix6xX::zeros(model.nv);
    let n = 20_000;
    let q = |i: usize| &qs[i % qs.len()];

    // Three passes over every figure, keeping each one's best: a shared machine's slow
    // stretches (clock ramp-up, neighbours) then cannot land on one figure only.
    let mut best = [f64::INFINITY; 6];
    for _pass in 0..3 {
        let fk = time(n, |i| {
            robots::forward_kinematics(&model, &mut data, black_box(q(i)))
        });
        let fk_jac = time(n, |i| {
            robots::forward_kinematics(&model, &mut data, black_box(q(i)));
            robots::compute_joint_jacobians(&model, &data, &mut jac);
        });
        let all_frames: Vec<usize> = (0..model.frames.len()).collect();
        let contacts: Vec<usize> = model.contacts.iter().map(|c| c.frame).collect();
        let mut fk_and_frame_jacobians = |iters: usize, frames: &[usize]| {
            time(iters, |i| {
                robots::forward_kinematics(&model, &mut data, black_box(q(i)));
                robots::compute_joint_jacobians(&model, &data, &mut jac);
                for &f in frames {
                    robots::frame_jacobian(
                        &model,
                        &data,
                        &jac,
                        f,
                        ReferenceFrame::LocalWorldAligned,
                        &mut out,
                    );
                    black_box(&out);
                }
            })
        };
        let fk_frames = fk_and_frame_jacobians(n / 4, &all_frames);
        let fk_contacts = fk_and_frame_jacobians(n, &contacts);
        // Pinocchio's jacobianCenterOfMass and computeCentroidalMap run FK themselves: time the same.
        let jcom = time(n, |i| {
            robots::forward_kinematics(&model, &mut data, black_box(q(i)));
            robots::com_jacobian(&model, &data, &mut com);
        });
        let cmap = time(n, |i| {
            robots::forward_kinematics(&model, &mut data, black_box(q(i)));
            robots::centroidal_map(&model, &data, &mut cen);
        });

        for (b, x) in best
            .iter_mut()
            .zip([fk, fk_jac, fk_contacts, fk_frames, jcom, cmap])
        {
            *b = b.min(x);
        }
    }
    let [fk, fk_jac, fk_contacts, fk_frames, jcom, cmap] = best;
    let rows: Vec<(&str, f64, &str)> = vec![
        ("fk (30 bodies, 39 link frames)", fk, "fk"),
        ("fk + joint Jacobians (6×35)", fk_jac, "fk_jac"),
        ("fk + 4 contact-frame Jacobians", fk_contacts, "fk_contacts"),
        ("fk + all 39 frame Jacobians", fk_frames, "fk_frames"),
        ("fk + CoM + CoM Jacobian", jcom, "jcom"),
        ("fk + centroidal map", cmap, "cmap"),
    ];
    let pin = pinocchio_figures();
    println!(
        "G1 29-DoF kinematics, ns per call (best of 3 passes × 30 rounds, {} configurations)",
        qs.len()
    );
    println!("{:<36} {:>10} {:>14}", "call", "Rust", "Pinocchio/py");
    for (name, ns, key) in &rows {
        let p = pin
            .as_ref()
            .and_then(|v| v.get(*key).and_then(|x| x.as_f64()))
            .map_or("-".to_string(), |x| format!("{x:.0}"));
        println!("{name:<36} {ns:>10.0} {p:>14}");
    }
    match &pin {
        Some(_) => println!(
            "(Pinocchio through its Python bindings: each figure includes the Python call overhead)"
        ),
        None => println!("(Pinocchio not installed: pip install pin for the side-by-side figures)"),
    }
    println!(
        "targets: fk <= 1000 ns: {}; fk + joint Jacobians (every frame Jacobian is a column selection of them) <= 2000 ns: {}",
        if fk <= 1000.0 { "met" } else { "MISSED" },
        if fk_jac <= 2000.0 { "met" } else { "MISSED" }
    );
}

/// Runs `benches/pin_bench.py` on the same model file; `None` when Pinocchio is unavailable.
fn pinocchio_figures() -> Option<serde_json::Value> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out =
        Command::new(std::env::var("MOTIONDISCO_PYTHON").unwrap_or_else(|_| "python3".into()))
            .arg(dir.join("benches/pin_bench.py"))
            .arg(dir.join("g1/g1_29dof.urdf"))
            .output()
            .ok()?;
    if !out.status.success() {
        eprintln!(
            "pin_bench.py: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}
