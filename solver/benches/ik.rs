//! Kinematic-check benchmark: wall time per plan (one core), over the eight reference plans
//! (the targets' set: median < 0.3 s, max < 1 s) and over those with the intent-skipping ones.
//! Run with `cargo bench -p solver`. `BENCH_QP=structured`
//! solves the QPs with the structured interior point instead of clarabel, for comparison;
//! `BENCH_PLAN=text` runs only the plans whose fixture name contains `text`. The `lin ms`
//! column is one linearisation of the whole plan at its warm start (the mean of
//! [`LIN_REPEATS`]), the part of each SQP iteration outside the QP. `BENCH_REPEAT=n` checks
//! each plan n times and reports the fastest (the check is deterministic; the machine's
//! speed is not). The `factors` column counts the KKT factorisations of all the check's QPs
//! (each interior point's start and iterations): the work, as reproducible as the verdict.
//! Each plan is also checked by the check before the prefix verdict
//! ([`solver::ik::check_by_bisection`], the `old` columns), and the failing and the feasible
//! checks are summed up apart, old and new side by side, against issue 49's targets (failing:
//! median <= 2 s, max <= 10 s; feasible: median <= 0.3 s, max <= 5 s).

use std::path::PathBuf;
use std::time::Instant;

use scenes::program::{Limits, evaluate};
use scenes::{SceneLibrary, TaskId};
use solver::ik::problem::Problem;
use solver::ik::{Report, Settings, Weights, check, check_by_bisection, guess, plan as layout};

/// Linearisations timed per plan.
const LIN_REPEATS: usize = 10;

/// (task, fixture) pairs: the reference plans and the intent-skipping ones.
const PLANS: &[(&str, &str)] = &[
    ("banana/default/grasp_banana", "banana.py"),
    ("banana/default/grasp_banana", "banana_from_table.py"),
    (
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
    ),
    (
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2_from_floor.py",
    ),
    (
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1.py",
    ),
    (
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1_from_floor.py",
    ),
    (
        "climb_table_box/default/on_table_with_box",
        "climb_table_box.py",
    ),
    (
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place.py",
    ),
    (
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place_short_walk.py",
    ),
    ("box_stacking/default/stack_three", "box_stacking.py"),
    (
        "move_through_clutter/default/reach_exit",
        "move_through_clutter.py",
    ),
    (
        "move_through_clutter/default/reach_exit",
        "move_through_clutter_boxes_left.py",
    ),
    (
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place.py",
    ),
    (
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place_no_pull_out.py",
    ),
];

fn main() {
    let lib = match SceneLibrary::builtin() {
        Ok(l) => l,
        Err(e) => return eprintln!("scenes: {e}"),
    };
    let model = robots::g1::model();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/plans");
    let (mut times, mut reference_times) = (Vec::new(), Vec::new());
    // (new time s, old time s) of the plans the check finds feasible, and of those it fails.
    let (mut feasible, mut failing) = (Vec::new(), Vec::new());
    println!(
        "{:<58} {:>6} {:>9} {:>6} {:>7} {:>8} {:>8} {:>7} {:>9} {:>7}",
        "plan", "modes", "verdict", "solves", "QPs", "factors", "time s", "lin ms", "old", "old s"
    );
    let only = std::env::var("BENCH_PLAN").unwrap_or_default();
    for (id, file) in PLANS.iter().filter(|(_, f)| f.contains(only.as_str())) {
        let (Ok(tid), Ok(src)) = (TaskId::parse(id), std::fs::read_to_string(dir.join(file)))
        else {
            continue;
        };
        let Ok(task) = lib.task(&tid) else { continue };
        let Ok((plan, _)) = evaluate(&task.scene, &src, &Limits::default()) else {
            continue;
        };
        let settings = Settings {
            structured: std::env::var("BENCH_QP").is_ok_and(|v| v == "structured"),
            active_set: std::env::var("BENCH_QP").is_ok_and(|v| v == "active"),
            ..Settings::default()
        };
        let repeats: usize = std::env::var("BENCH_REPEAT")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let fastest = |f: &dyn Fn() -> Report| {
            let mut r = f();
            for _ in 1..repeats {
                r.solve_time = r.solve_time.min(f().solve_time);
            }
            r
        };
        let r = fastest(&|| check(&task.scene, &model, &plan, &settings));
        let old = fastest(&|| check_by_bisection(&task.scene, &model, &plan, &settings));
        let problem = Problem::new(
            &task.scene,
            &model,
            layout::layout(&plan.modes),
            Weights::default(),
        );
        let start = guess::warm_start(&problem, &plan);
        let t0 = Instant::now();
        for _ in 0..LIN_REPEATS {
            std::hint::black_box(problem.linearize(&start));
        }
        let lin_ms = t0.elapsed().as_secs_f64() * 1e3 / LIN_REPEATS as f64;
        let verdict = |r: &Report| {
            if r.feasible {
                "feasible".to_string()
            } else {
                format!("fails@{}", r.failed_mode.unwrap_or(0))
            }
        };
        println!(
            "{:<58} {:>6} {:>9} {:>6} {:>7} {:>8} {:>8.2} {:>7.2} {:>9} {:>7.2}",
            format!("{id} {file}"),
            r.modes,
            verdict(&r),
            r.solves,
            r.iterations,
            r.factorisations,
            r.solve_time,
            lin_ms,
            verdict(&old),
            old.solve_time
        );
        if r.feasible {
            &mut feasible
        } else {
            &mut failing
        }
        .push((r.solve_time, old.solve_time));
        times.push((r.solve_time, r.factorisations));
        // A reference plan is the scene's own file; the others skip its intent.
        if id
            .split('/')
            .next()
            .is_some_and(|scene| *file == format!("{scene}.py"))
        {
            reference_times.push((r.solve_time, r.factorisations));
        }
    }
    summary("reference plans", reference_times);
    summary("all plans", times);
    side_by_side("failing checks", &failing, (2.0, 10.0));
    side_by_side("feasible checks", &feasible, (0.3, 5.0));
}

/// Median (the mean of the middle two for an even count) and max of `times`.
fn median_max(mut times: Vec<f64>) -> Option<(f64, f64)> {
    times.sort_by(f64::total_cmp);
    let n = times.len();
    let last = *times.last()?;
    Some((0.5 * (times[(n - 1) / 2] + times[n / 2]), last))
}

/// Prints the median and max of the new and the old times of `runs` (new s, old s) against
/// the `targets` (median, max) s.
fn side_by_side(what: &str, runs: &[(f64, f64)], (median_target, max_target): (f64, f64)) {
    let new = median_max(runs.iter().map(|r| r.0).collect());
    let old = median_max(runs.iter().map(|r| r.1).collect());
    let (Some((m, x)), Some((om, ox))) = (new, old) else {
        return;
    };
    let met = |v: f64, t: f64| if v <= t { "met" } else { "MISSED" };
    println!(
        "{what} ({}): median {m:.2} s (old {om:.2} s; target <= {median_target} s: {}), max {x:.2} s (old {ox:.2} s; target <= {max_target} s: {})",
        runs.len(),
        met(m, median_target),
        met(x, max_target)
    );
}

/// Prints the median (the mean of the middle two for an even count) and max of the times,
/// and the factorisations summed, of `runs` (time s, factorisations).
fn summary(what: &str, runs: Vec<(f64, usize)>) {
    if runs.is_empty() {
        return;
    }
    let factors: usize = runs.iter().map(|r| r.1).sum();
    let n = runs.len();
    let Some((median, max)) = median_max(runs.iter().map(|r| r.0).collect()) else {
        return;
    };
    println!(
        "{what} ({n}): median {median:.2} s (target < 0.3 s: {}), max {max:.2} s (target < 1 s: {}), {factors} factorisations",
        if median < 0.3 { "met" } else { "MISSED" },
        if max < 1.0 { "met" } else { "MISSED" }
    );
}
