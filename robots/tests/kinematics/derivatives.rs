//! Every analytic derivative against central finite differences along the tangent space.

use robots::spatial::{Mat3, Vec3};
use robots::{Model, ReferenceFrame, g1};

use crate::support::{Eval, random_pairs};

const H: f64 = 1e-6;
const TOL: f64 = 1e-7;

fn step(model: &Model, q: &[f64], k: usize, h: f64) -> Vec<f64> {
    let mut v = vec![0.0; model.nv];
    v[k] = h;
    let mut out = vec![0.0; model.nq];
    robots::config::integrate(model, q, &v, &mut out);
    out
}

/// World angular velocity from two rotations `dt` apart: vee(log(R1 R0ᵀ)) / dt, with the log
/// taken as the skew part (exact to O(θ³); acos-based logs lose half the digits at θ ≈ 1e-6).
fn angular_rate(r0: &Mat3, r1: &Mat3, dt: f64) -> Vec3 {
    let rel = r1 * r0.transpose();
    Vec3::new(
        rel[(2, 1)] - rel[(1, 2)],
        rel[(0, 2)] - rel[(2, 0)],
        rel[(1, 0)] - rel[(0, 1)],
    ) / (2.0 * dt)
}

#[test]
fn frame_jacobians_match_finite_differences() {
    let m = g1::model();
    let (mut lo, mut hi) = (Eval::new(&m), Eval::new(&m));
    let mut ev = Eval::new(&m);
    let mut worst: f64 = 0.0;
    for (q, _) in random_pairs(&m, 11, 6) {
        ev.at(&m, &q);
        let jacs: Vec<_> = (0..m.frames.len())
            .map(|f| ev.frame_jacobian(&m, f, ReferenceFrame::LocalWorldAligned))
            .collect();
        for k in 0..m.nv {
            lo.at(&m, &step(&m, &q, k, -H));
            hi.at(&m, &step(&m, &q, k, H));
            for (f, j) in jacs.iter().enumerate() {
                let (a, b) = (lo.data.frame(f), hi.data.frame(f));
                let lin = (b.trans - a.trans) / (2.0 * H);
                let ang = angular_rate(&a.rot, &b.rot, 2.0 * H);
                for r in 0..3 {
                    worst = worst
                        .max((j[(r, k)] - lin[r]).abs())
                        .max((j[(3 + r, k)] - ang[r]).abs());
                }
            }
        }
    }
    assert!(
        worst < TOL,
        "frame Jacobians differ from finite differences by {worst:e}"
    );
}

#[test]
fn point_jacobian_matches_finite_differences() {
    let m = g1::model();
    let mut ev = Eval::new(&m);
    let (mut lo, mut hi) = (Eval::new(&m), Eval::new(&m));
    let palm = m.contact_for_channel("right_ee").unwrap().clone();
    for (q, _) in random_pairs(&m, 12, 4) {
        ev.at(&m, &q);
        let at = |e: &Eval| {
            e.data.body_pose[palm.body]
                .compose(&palm.placement)
                .act_point(&Vec3::new(0.03, -0.02, 0.0))
        };
        let j = ev.point_jacobian(&m, palm.body, &at(&ev));
        for k in 0..m.nv {
            lo.at(&m, &step(&m, &q, k, -H));
            hi.at(&m, &step(&m, &q, k, H));
            let fd = (at(&hi) - at(&lo)) / (2.0 * H);
            for r in 0..3 {
                assert!(
                    (j[(r, k)] - fd[r]).abs() < TOL,
                    "column {k} row {r}: {} vs {}",
                    j[(r, k)],
                    fd[r]
                );
            }
        }
    }
}

#[test]
fn com_jacobian_matches_finite_differences() {
    let m = g1::model();
    let mut ev = Eval::new(&m);
    let (mut lo, mut hi) = (Eval::new(&m), Eval::new(&m));
    for (q, _) in random_pairs(&m, 13, 6) {
        ev.at(&m, &q);
        for k in 0..m.nv {
            lo.at(&m, &step(&m, &q, k, -H));
            hi.at(&m, &step(&m, &q, k, H));
            let fd = (hi.com.com - lo.com.com) / (2.0 * H);
            for r in 0..3 {
                assert!(
                    (ev.com.jacobian[(r, k)] - fd[r]).abs() < TOL,
                    "CoM Jacobian column {k}"
                );
            }
        }
    }
}

/// `A_G v` equals the momentum summed body by body from finite-difference velocities.
#[test]
fn centroidal_map_gives_the_momentum_of_finite_difference_motion() {
    let m = g1::model();
    let mut ev = Eval::new(&m);
    let (mut lo, mut hi) = (Eval::new(&m), Eval::new(&m));
    for (q, v) in random_pairs(&m, 14, 6) {
        ev.at(&m, &q);
        let h = &ev.cen.map * nalgebra::DVector::from_column_slice(&v);
        let (mut qm, mut qp) = (vec![0.0; m.nq], vec![0.0; m.nq]);
        let scaled = |s: f64| v.iter().map(|x| x * s).collect::<Vec<_>>();
        robots::config::integrate(&m, &q, &scaled(-H), &mut qm);
        robots::config::integrate(&m, &q, &scaled(H), &mut qp);
        lo.at(&m, &qm);
        hi.at(&m, &qp);
        let g = ev.cen.com;
        let (mut lin, mut ang) = (Vec3::zeros(), Vec3::zeros());
        for b in 0..m.nbodies() {
            let inr = &m.body_inertia[b];
            let c = |e: &Eval| e.data.body_pose[b].act_point(&inr.com);
            let cdot = (c(&hi) - c(&lo)) / (2.0 * H);
            let w = angular_rate(
                &lo.data.body_pose[b].rot,
                &hi.data.body_pose[b].rot,
                2.0 * H,
            );
            let r = ev.data.body_pose[b].rot;
            lin += cdot * inr.mass;
            ang += (c(&ev) - g).cross(&cdot) * inr.mass + r * inr.rot * r.transpose() * w;
        }
        for i in 0..3 {
            assert!(
                (h[i] - lin[i]).abs() < 1e-6 && (h[3 + i] - ang[i]).abs() < 1e-6,
                "momentum {h:?} vs {lin:?} {ang:?}"
            );
        }
        // The linear rows are the total mass times the CoM Jacobian.
        let jl = &ev.com.jacobian * m.total_mass;
        assert!((ev.cen.map.rows(0, 3) - jl).abs().max() < 1e-12);
    }
}

#[test]
fn difference_inverts_integrate() {
    let m = g1::model();
    let mut pairs = random_pairs(&m, 15, 20);
    // Tiny steps too: the solver differences configurations a few micro-radians apart.
    // (Absolute 1e-15 allowance: positions of order 1 differ by 1e-7, so digits cancel.)
    let tiny: Vec<_> = random_pairs(&m, 16, 10)
        .into_iter()
        .map(|(q, v)| (q, v.iter().map(|x| x * 1e-7).collect::<Vec<_>>()))
        .collect();
    pairs.extend(tiny);
    for (q, v) in pairs {
        let scale = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let mut q1 = vec![0.0; m.nq];
        robots::config::integrate(&m, &q, &v, &mut q1);
        let mut back = vec![0.0; m.nv];
        robots::config::difference(&m, &q, &q1, &mut back);
        for k in 0..m.nv {
            assert!(
                (back[k] - v[k]).abs() < 1e-11 * scale + 1e-15,
                "tangent {k}: {} vs {}",
                back[k],
                v[k]
            );
        }
        let n: f64 = q1[3..7].iter().map(|x| x * x).sum();
        assert!(
            (n - 1.0).abs() < 1e-14,
            "integrate keeps the quaternion unit"
        );
    }
}

/// Central-difference step for the tests below: it balances the truncation error (h²) against
/// rounding (ε/h), so both stay near ε^(2/3) ≈ 4e-11 relative on quantities of order one.
fn central_step() -> f64 {
    f64::EPSILON.cbrt()
}

/// Largest entry of `a − b` relative to the largest entry of `b` (normwise, so entries that
/// vanish analytically do not divide by zero).
fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// Every relative-error test below asks this (the task's bound: derivatives good to six
/// digits, far above the step's ε^(2/3) floor).
const REL_TOL: f64 = 1e-6;

/// `∂(A_G(q) v)/∂q` against central differences of `A_G(q ⊕ ±h e_k) v`.
#[test]
fn centroidal_momentum_derivative_matches_finite_differences() {
    let m = g1::model();
    let h = central_step();
    let mut ev = Eval::new(&m);
    let (mut lo, mut hi) = (Eval::new(&m), Eval::new(&m));
    let mut worst: f64 = 0.0;
    for (q, v) in random_pairs(&m, 17, 6) {
        ev.at(&m, &q);
        robots::centroidal_momentum_derivative(&m, &ev.data, &mut ev.cen, &v);
        let vv = nalgebra::DVector::from_column_slice(&v);
        let mut fd = nalgebra::Matrix6xX::<f64>::zeros(m.nv);
        for k in 0..m.nv {
            lo.at(&m, &step(&m, &q, k, -h));
            hi.at(&m, &step(&m, &q, k, h));
            let d = (&hi.cen.map * &vv - &lo.cen.map * &vv) / (2.0 * h);
            fd.column_mut(k).copy_from(&d);
        }
        worst = worst.max(relative_error(ev.cen.dh_dq.as_slice(), fd.as_slice()));
    }
    assert!(worst < REL_TOL, "dh/dq differs by {worst:e} (relative)");
}

/// Configuration pairs whose relative base rotation is large (independent random draws) and
/// small (a short step, inside the series branch of the Lie-group Jacobians).
fn difference_pairs(m: &Model) -> Vec<(Vec<f64>, Vec<f64>)> {
    let far = random_pairs(m, 18, 6);
    let mut out: Vec<_> = far
        .windows(2)
        .map(|w| (w[0].0.clone(), w[1].0.clone()))
        .collect();
    for (q, v) in random_pairs(m, 19, 4) {
        let mut q1 = vec![0.0; m.nq];
        let short: Vec<f64> = v.iter().map(|x| x * 3e-3).collect();
        robots::config::integrate(m, &q, &short, &mut q1);
        out.push((q, q1));
    }
    out
}

/// The base block of a Jacobian by central differences, column-major 6 × 6 (nalgebra's order):
/// `f(k, s)` is the tangent-valued function moved by `s` along base direction `k`.
fn base_columns(h: f64, f: impl Fn(usize, f64) -> Vec<f64>) -> Vec<f64> {
    (0..6)
        .flat_map(|k| {
            let (a, b) = (f(k, h), f(k, -h));
            (0..6).map(move |r| (a[r] - b[r]) / (2.0 * h))
        })
        .collect()
}

/// The base blocks of `dDifference` against central differences along `q0 ⊕ ε` and `q1 ⊕ ε`.
#[test]
fn difference_jacobians_match_finite_differences() {
    let m = g1::model();
    let h = central_step();
    let mut worst: f64 = 0.0;
    let d = |a: &[f64], b: &[f64]| {
        let mut out = vec![0.0; m.nv];
        robots::config::difference(&m, a, b, &mut out);
        out
    };
    for (q0, q1) in difference_pairs(&m) {
        let (d0, d1) = robots::config::difference_base_jacobians(&q0, &q1);
        let fd0 = base_columns(h, |k, s| d(&step(&m, &q0, k, s), &q1));
        let fd1 = base_columns(h, |k, s| d(&q0, &step(&m, &q1, k, s)));
        worst = worst
            .max(relative_error(d0.as_slice(), &fd0))
            .max(relative_error(d1.as_slice(), &fd1));
    }
    assert!(
        worst < REL_TOL,
        "dDifference differs by {worst:e} (relative)"
    );
}

/// The base blocks of `dIntegrate` against central differences, read as tangents at the result.
#[test]
fn integrate_jacobians_match_finite_differences() {
    let m = g1::model();
    let h = central_step();
    let mut worst: f64 = 0.0;
    let mut pairs = random_pairs(&m, 20, 6);
    pairs.extend(
        random_pairs(&m, 21, 3)
            .into_iter()
            .map(|(q, v)| (q, v.iter().map(|x| x * 3e-3).collect())),
    );
    for (q, v) in pairs {
        let (dq, dv) = robots::config::integrate_base_jacobians(&v);
        let at = |q: &[f64], v: &[f64]| {
            let mut out = vec![0.0; m.nq];
            robots::config::integrate(&m, q, v, &mut out);
            out
        };
        let r = at(&q, &v);
        let tangent = |x: &[f64]| {
            let mut out = vec![0.0; m.nv];
            robots::config::difference(&m, &r, x, &mut out);
            out
        };
        let fq = base_columns(h, |k, s| tangent(&at(&step(&m, &q, k, s), &v)));
        let fv = base_columns(h, |k, s| {
            let mut vs = v.clone();
            vs[k] += s;
            tangent(&at(&q, &vs))
        });
        worst = worst
            .max(relative_error(dq.as_slice(), &fq))
            .max(relative_error(dv.as_slice(), &fv));
    }
    assert!(
        worst < REL_TOL,
        "dIntegrate differs by {worst:e} (relative)"
    );
}
