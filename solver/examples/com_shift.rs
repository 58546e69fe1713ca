//! Solves the double-support CoM shift ([`solver::com_shift`]) with the project's SQP, prints
//! its figures and writes the problem (model, settings, warm start, a kinematics check point)
//! and the solution as JSON for `bench/ipopt_com_shift.py`, which solves the same problem with
//! CasADi + IPOPT.
//!
//! `cargo run --release -p solver --example com_shift -- [OUT.json] [--tol T] [--intervals N]
//! [--optimality R] [--first-feasible] [--structured] [--interior-point] [--cost-scale K]`:
//! `--optimality` sets the relative cost change that ends the minimisation
//! ([`solver::sqp::Settings::optimality`]), `--first-feasible` stops at the first feasible
//! iterate as the TO does, `--structured` solves the QPs with the structured interior point,
//! `--interior-point` leaves out the predicted active set (an interior point answers every
//! QP), `--cost-scale` multiplies the cost weights.

use solver::com_shift::{Problem, Settings, document, solve};

fn main() {
    let mut out = None;
    let mut settings = Settings::default();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let value = |args: &mut dyn Iterator<Item = String>| {
            args.next()
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or_else(|| {
                    eprintln!("com_shift: {a} needs a number");
                    std::process::exit(2)
                })
        };
        match a.as_str() {
            "--tol" => settings.sqp.tol = value(&mut args),
            "--optimality" => settings.sqp.optimality = Some(value(&mut args)),
            "--rho" => settings.sqp.rho = value(&mut args),
            "--first-feasible" => settings.sqp.optimality = None,
            "--structured" => settings.sqp.structured = true,
            "--interior-point" => settings.sqp.active_set = false,
            "--cost-scale" => {
                let k = value(&mut args);
                settings.w_jerk *= k;
                settings.w_posture *= k;
                settings.w_force *= k;
            }
            "--intervals" => settings.intervals = value(&mut args) as usize,
            _ => out = Some(a),
        }
    }
    let model = robots::g1::model();
    let p = match Problem::new(&model, settings) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("com_shift: {e}");
            std::process::exit(2)
        }
    };
    let res = solve(&p);
    let x = &res.state;
    let knots = p.knots();
    let objective = p.objective(x);
    println!(
        "sqp: {:?} after {} iterations, objective {objective:.6e}, max violation {:.2e}, {:.3} s ({:.3} ms per knot-iteration), {} of {} QPs by the predicted active set",
        res.status,
        res.info.iterations,
        res.info.max_violation,
        res.info.solve_time,
        1e3 * res.info.solve_time / (knots * res.info.iterations.max(1)) as f64,
        res.info.active_set_qps,
        res.info.qps,
    );
    let Some(path) = out else { return };
    let doc = document(&p, &res);
    if let Err(e) = std::fs::write(&path, doc.to_string()) {
        eprintln!("com_shift: cannot write {path}: {e}");
        std::process::exit(1)
    }
}
