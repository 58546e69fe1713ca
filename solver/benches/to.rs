//! TO benchmark: wall time per plan and per knot-iteration over the feasible reference plans
//! (one core), the penalty SQP and the interior point side by side on each plan. Run with
//! `cargo bench -p solver --bench to`. `TO_BENCH_MODES=n` optimises the first n modes of each
//! plan only; `TO_BENCH_ITERS=n` caps either solver's iterations; `TO_BENCH_METHOD=sqp|ipm`
//! runs one solver alone; `BENCH_QP=clarabel` solves the SQP's QPs with clarabel.

use std::path::PathBuf;

use scenes::program::{Limits, evaluate};
use scenes::{SceneLibrary, TaskId};

#[path = "../tests/common/reference.rs"]
mod reference;
use reference::PLANS;

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn main() {
    let lib = match SceneLibrary::builtin() {
        Ok(l) => l,
        Err(e) => return eprintln!("scenes: {e}"),
    };
    let model = robots::g1::model();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/plans");
    let mut settings = solver::to::Settings::default();
    if let Some(n) = env_usize("TO_BENCH_ITERS") {
        settings.sqp.max_iter = n;
        settings.nlp.max_iter = n;
    }
    let methods: Vec<(&str, solver::to::Method)> = [
        ("sqp", solver::to::Method::Sqp),
        ("ipm", solver::to::Method::InteriorPoint),
    ]
    .into_iter()
    .filter(|(name, _)| std::env::var("TO_BENCH_METHOD").map_or(true, |m| m == *name))
    .collect();
    settings.sqp.structured = std::env::var("BENCH_QP").map_or(true, |v| v != "clarabel");
    let ik_settings = solver::ik::Settings::default();
    println!(
        "{:<52} {:>6} {:>5} {:>5} {:>6} {:>9} {:>5} {:>9} {:>8} {:>12}",
        "plan",
        "solver",
        "modes",
        "knots",
        "vars",
        "converged",
        "iters",
        "cost",
        "time s",
        "ms/knot-iter"
    );
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); methods.len()];
    for (id, file) in PLANS {
        let (Ok(tid), Ok(src)) = (TaskId::parse(id), std::fs::read_to_string(dir.join(file)))
        else {
            continue;
        };
        let Ok(task) = lib.task(&tid) else { continue };
        let Ok((mut plan, _)) = evaluate(&task.scene, &src, &Limits::default()) else {
            continue;
        };
        if let Some(n) = env_usize("TO_BENCH_MODES") {
            plan.modes.truncate(n);
            plan.sources.truncate(n);
        }
        let ik = solver::ik::check(&task.scene, &model, &plan, &ik_settings);
        for (m, (name, method)) in methods.iter().enumerate() {
            let settings = solver::to::Settings {
                method: *method,
                ..settings.clone()
            };
            let r = match solver::to::optimize(
                &task.scene,
                &model,
                &plan,
                &task.goal().targets,
                &ik,
                &settings,
            ) {
                Ok(r) => r,
                Err(e) => {
                    println!(
                        "{id:<52} {name:>6} {:>5} not optimised: {e:?}",
                        plan.modes.len()
                    );
                    continue;
                }
            };
            let per = r.solve_time * 1e3 / (r.knots * r.iterations.max(1)) as f64;
            println!(
                "{id:<52} {name:>6} {:>5} {:>5} {:>6} {:>9} {:>5} {:>9.4} {:>8.2} {:>12.2}",
                plan.modes.len(),
                r.knots,
                r.variables,
                r.converged,
                r.iterations,
                r.cost,
                r.solve_time,
                per
            );
            times[m].push(r.solve_time);
        }
    }
    for ((name, _), times) in methods.iter().zip(&mut times) {
        times.sort_by(f64::total_cmp);
        if let Some(max) = times.last() {
            println!(
                "{name}: TO time per plan over {} plans: median {:.2} s, max {:.2} s",
                times.len(),
                times[times.len() / 2],
                max
            );
        }
    }
}
