//! TO linearisation benchmark: the time to build one linearisation (rows, costs and their
//! gradients) of the box-lift plan (PPP2's reference plan cut after the box is lifted) and of
//! longer prefixes of it, with the dynamics rows' gradients by forward differences (how the
//! TO linearised before) and analytic, at the warm start. One core. Run with
//! `cargo bench -p solver --bench to_linearize`; `LINEARIZE_BENCH_MODES=3,5,9` picks the
//! prefixes (default 5, the box lift, and 9). Columns: the kinematic rows alone (analytic in
//! both, shared), the whole linearisation with forward differences and analytic, their
//! ratio, the ratio of the dynamics parts alone (whole less kinematic), and the largest
//! difference between the two gradients (the forward differences' own error).

use std::path::PathBuf;
use std::time::Instant;

use scenes::program::{Limits, evaluate};
use scenes::{SceneLibrary, TaskId};
use solver::sqp::Nlp;
use solver::to::problem::Differences;

const TASK: &str = "parkour_pick_place_2/default/place_box_on_table";
const FILE: &str = "parkour_pick_place_2.py";

/// Mean wall time of `f` in ms, repeated until a second has passed (at least twice).
fn time_ms(mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut n = 0u32;
    while n < 2 || start.elapsed().as_secs_f64() < 1.0 {
        f();
        n += 1;
    }
    start.elapsed().as_secs_f64() * 1e3 / f64::from(n)
}

fn main() {
    let lib = match SceneLibrary::builtin() {
        Ok(l) => l,
        Err(e) => return eprintln!("scenes: {e}"),
    };
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/plans");
    let (Ok(tid), Ok(src)) = (TaskId::parse(TASK), std::fs::read_to_string(dir.join(FILE))) else {
        return eprintln!("{TASK}: task or fixture missing");
    };
    let Ok(task) = lib.task(&tid) else {
        return eprintln!("{TASK}: no such task");
    };
    let Ok((full, _)) = evaluate(&task.scene, &src, &Limits::default()) else {
        return eprintln!("{FILE}: does not evaluate");
    };
    let prefixes: Vec<usize> = std::env::var("LINEARIZE_BENCH_MODES")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![5, 9]);
    let model = robots::g1::model();
    let settings = solver::to::Settings::default();
    println!(
        "{:<10} {:>5} {:>6} {:>6} {:>9} {:>9} {:>12} {:>8} {:>8} {:>12}",
        "plan",
        "knots",
        "vars",
        "rows",
        "kin ms",
        "FD ms",
        "analytic ms",
        "speedup",
        "dyn x",
        "max |Δ grad|"
    );
    for modes in prefixes {
        let mut plan = full.clone();
        plan.modes.truncate(modes);
        plan.sources.truncate(modes);
        let ik = solver::ik::check(&task.scene, &model, &plan, &solver::ik::Settings::default());
        let targets = &task.goal().targets;
        let Ok((p, st)) = solver::to::setup(&task.scene, &model, &plan, targets, &ik, &settings)
        else {
            println!(
                "PPP2 x{modes:<5} not set up (kinematic check: {})",
                ik.feedback
            );
            continue;
        };
        let fd_step = Differences::Forward(1e-6);
        let fd = time_ms(|| {
            std::hint::black_box(p.linearize_by_differences(&st, fd_step));
        });
        let an = time_ms(|| {
            std::hint::black_box(p.linearize(&st));
        });
        // The kinematic rows (collision, contacts, limits) are analytic in both and shared.
        let kin = time_ms(|| {
            std::hint::black_box(p.kin.linearize(&st.kin));
        });
        // How far the forward differences are from the analytic gradients (their own error).
        let ((ra, _), (rf, _)) = (p.linearize(&st), p.linearize_by_differences(&st, fd_step));
        let worst = ra
            .iter()
            .zip(&rf)
            .flat_map(|(a, f)| {
                let along = |jac: &[(usize, f64)], i: usize| -> f64 {
                    jac.iter().filter(|e| e.0 == i).map(|e| e.1).sum()
                };
                a.jac
                    .iter()
                    .chain(&f.jac)
                    .map(move |&(i, _)| (along(&a.jac, i) - along(&f.jac, i)).abs())
            })
            .fold(0.0f64, f64::max);
        println!(
            "{:<10} {:>5} {:>6} {:>6} {:>9.2} {:>9.2} {:>12.2} {:>8.1} {:>8.1} {:>12.2e}",
            format!("PPP2 x{modes}"),
            p.knots(),
            p.n(),
            ra.len(),
            kin,
            fd,
            an,
            fd / an,
            (fd - kin) / (an - kin).max(1e-9),
            worst
        );
    }
}
