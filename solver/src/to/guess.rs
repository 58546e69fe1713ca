//! The TO's warm start from the kinematic check: configurations and object poses interpolated
//! through the check's switch and interior knots, durations from how far each mode moves,
//! velocities and accelerations by differences, forces from a static split of the weights.

use robots::spatial::Vec3;

use super::problem::{Anchor, GRAVITY, Problem, State};
use crate::ik::problem::State as KinState;
use crate::ik::{KnotOut, Report};

/// Speeds the guessed durations assume: base and objects (m/s), joints (rad/s).
const BASE_SPEED: f64 = 0.3;
const JOINT_SPEED: f64 = 1.0;
/// The shortest guessed mode, s.
const SHORTEST: f64 = 0.5;

fn lerp_q(p: &Problem, a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
    let model = p.kin.model;
    let mut d = vec![0.0; model.nv];
    robots::config::difference(model, a, b, &mut d);
    d.iter_mut().for_each(|x| *x *= s);
    let mut out = vec![0.0; model.nq];
    robots::config::integrate(model, a, &d, &mut out);
    out
}

fn lerp_obj(a: &KnotOut, b: &KnotOut, s: f64) -> Vec<[f64; 4]> {
    a.objects
        .iter()
        .zip(&b.objects)
        .map(|((_, x), (_, y))| {
            let mut o = [0.0; 4];
            for d in 0..3 {
                o[d] = x[d] + s * (y[d] - x[d]);
            }
            // The yaw turns the short way: two poses either side of ±π are a small turn.
            let turn = (y[3] - x[3] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            o[3] = x[3] + s * turn;
            o
        })
        .collect()
}

/// The farthest any object moves between two check knots, m.
fn object_travel(x: &KnotOut, y: &KnotOut) -> f64 {
    x.objects
        .iter()
        .zip(&y.objects)
        .map(|((_, u), (_, w))| Vec3::new(u[0] - w[0], u[1] - w[1], u[2] - w[2]).norm())
        .fold(0.0, f64::max)
}

/// The warm start of `p` from the check's `report` (feasible, over the same plan). `None`
/// when the two layouts' phases do not correspond.
pub fn warm_start(p: &Problem, report: &Report) -> Option<State> {
    let knots = &report.knots;
    let modes = p.modes;
    // The check's knots of each mode: (switch, interior).
    let mut interior = vec![None; modes];
    let mut switch = vec![None; modes];
    for (i, k) in knots.iter().enumerate() {
        if k.mode < modes {
            if k.switch {
                switch[k.mode] = Some(i);
            } else {
                interior[k.mode] = Some(i);
            }
        }
    }
    let at = |m: usize| -> Option<(usize, usize, usize)> {
        let mid = interior[m]?;
        let start = if m == 0 { mid } else { switch[m]? };
        let end = if m + 1 < modes { switch[m + 1]? } else { mid };
        Some((start, mid, end))
    };
    let n = p.per_mode as f64;
    let nk = p.knots();
    let mut q = Vec::with_capacity(nk);
    let mut obj = Vec::with_capacity(nk);
    let mut t = vec![SHORTEST; modes];
    let mut in_mode = vec![0usize; modes];
    for k in 0..nk {
        let m = p.kin.layout.knots[k].mode;
        let (a, mid, b) = at(m)?;
        let j = in_mode[m];
        in_mode[m] += 1;
        let s = j as f64 / n;
        let (from, to, u) = if s < 0.5 {
            (&knots[a], &knots[mid], 2.0 * s)
        } else {
            (&knots[mid], &knots[b], 2.0 * s - 1.0)
        };
        q.push(lerp_q(p, &from.q, &to.q, u));
        obj.push(lerp_obj(from, to, u));
    }
    // Each mode moves through its check knots a → mid → b, each leg over half its
    // intervals: the interior point's modes last long enough for the faster leg at the
    // guessed speeds. The SQP keeps the net change a → b its settings were tuned on (from the
    // legs it no longer converges the whole climb: a sole 1 cm off at mode 8); it goes when
    // the interior point replaces it.
    let model = p.kin.model;
    let mut d = vec![0.0; model.nv];
    let mut leg = |x: &KnotOut, y: &KnotOut| -> f64 {
        robots::config::difference(model, &x.q, &y.q, &mut d);
        let base = Vec3::new(d[0], d[1], d[2]).norm();
        let turn = Vec3::new(d[3], d[4], d[5]).norm();
        let joints = d[6..].iter().fold(turn, |a, x| a.max(x.abs()));
        (base / BASE_SPEED)
            .max(joints / JOINT_SPEED)
            .max(object_travel(x, y) / BASE_SPEED)
    };
    let legs = p.settings.method == super::Method::InteriorPoint;
    for (m, tm) in t.iter_mut().enumerate() {
        let (a, mid, b) = at(m)?;
        let time = if legs {
            2.0 * leg(&knots[a], &knots[mid]).max(leg(&knots[mid], &knots[b]))
        } else {
            let (qa, qb) = (&knots[a].q, &knots[b].q);
            let base =
                ((qb[0] - qa[0]).powi(2) + (qb[1] - qa[1]).powi(2) + (qb[2] - qa[2]).powi(2))
                    .sqrt();
            let joints = qa[7..]
                .iter()
                .zip(&qb[7..])
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            (base / BASE_SPEED)
                .max(joints / JOINT_SPEED)
                .max(object_travel(&knots[a], &knots[b]) / BASE_SPEED)
        };
        *tm = time.max(SHORTEST).clamp(p.settings.t_min, p.settings.t_max);
    }
    if report.phases.len() != p.kin.layout.phases.len() {
        return None;
    }
    let kin = KinState {
        q,
        obj,
        phase: report.phases.clone(),
    };
    let nv = p.kin.model.nv;
    let ns = p.kin.movables.len();
    let mut st = State {
        kin,
        v: vec![vec![0.0; nv]; nk],
        a: vec![vec![0.0; nv]; nk],
        h: vec![[0.0; 6]; nk],
        w: vec![vec![[0.0; 4]; ns]; nk],
        f: p.forces.iter().map(|f| vec![[0.0; 3]; f.len()]).collect(),
        t,
    };
    for k in 0..nk.saturating_sub(1) {
        let dt = p.dt(&st, k);
        robots::config::difference(model, &st.kin.q[k], &st.kin.q[k + 1], &mut d);
        // The boundary knots start and end at rest.
        if k > 0 {
            st.v[k] = d.iter().map(|x| x / dt).collect();
        }
        for s in 0..ns {
            for c in 0..4 {
                st.w[k][s][c] = (st.kin.obj[k + 1][s][c] - st.kin.obj[k][s][c]) / dt;
            }
        }
    }
    for k in 0..nk.saturating_sub(1) {
        let dt = p.dt(&st, k);
        st.a[k] = st.v[k + 1]
            .iter()
            .zip(&st.v[k])
            .map(|(x, y)| (x - y) / dt)
            .collect();
    }
    let mut data = robots::Data::new(model);
    let mut cm = robots::Centroidal::new(model);
    for k in 0..nk {
        robots::forward_kinematics(model, &mut data, &st.kin.q[k]);
        robots::centroidal_map(model, &data, &mut cm);
        let h = &cm.map * nalgebra::DVector::from_column_slice(&st.v[k]);
        for r in 0..6 {
            st.h[k][r] = h[r] / model.total_mass;
        }
    }
    // Forces: the robot's weight over its sole corners (palms when no sole is down); each
    // object's weight over its support corners, or held between the palms by friction.
    let weight = p.weight();
    for k in 0..p.forces.len() {
        let pts = &p.forces[k];
        let soles = pts
            .iter()
            .filter(|f| f.on.is_none() && matches!(f.anchor, Anchor::Corner { .. }))
            .count();
        let palms = pts
            .iter()
            .filter(|f| matches!(f.anchor, Anchor::Origin { .. }))
            .count();
        for (i, fp) in pts.iter().enumerate() {
            let share = match (fp.on, fp.anchor) {
                (None, Anchor::Corner { .. }) => 1.0 / soles as f64,
                (None, Anchor::Origin { .. }) if soles == 0 => 1.0 / palms.max(1) as f64,
                (Some(s), _) => {
                    let o = p.kin.movables[s];
                    p.kin.scene.objects[o].mass * GRAVITY / 4.0 / weight
                }
                _ => {
                    // A palm on a held object squeezes it enough for friction to carry it,
                    // and takes half its weight (the object pushes the palm down).
                    let held = fp
                        .face
                        .slot
                        .map_or(0.0, |s| p.kin.scene.objects[p.kin.movables[s]].mass);
                    let squeeze = held * GRAVITY / p.settings.mu / weight;
                    let axes = p.face_axes(&st.kin, k, &fp.face);
                    let down = Vec3::new(0.0, 0.0, -0.5 * held * GRAVITY / weight);
                    st.f[k][i] = [
                        down.dot(&axes.column(0)),
                        down.dot(&axes.column(1)),
                        squeeze,
                    ];
                    continue;
                }
            };
            st.f[k][i] = [0.0, 0.0, share];
        }
    }
    Some(st)
}
