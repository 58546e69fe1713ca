//! Finite-difference gradients of the dynamics rows: the oracle the analytic gradients are
//! tested against, and the bench's baseline (the TO linearised this way before it had
//! analytic ones). Each configuration direction recomputes the knot's kinematics and each
//! other variable re-evaluates the interval on a copy of the whole state, so this costs
//! O(nv) kinematics per knot and time quadratic in the knots.

use super::{Problem, State, Workspace};

/// A finite-difference scheme for [`Problem::linearize_by_differences`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Differences {
    /// `(f(x + h) − f(x)) / h`.
    Forward(f64),
    /// `(f(x + h) − f(x − h)) / 2h`.
    Central(f64),
}

/// Rows' gradients, one sparse list per row.
pub(super) type Jac = Vec<Vec<(usize, f64)>>;

impl Differences {
    /// Appends to each row of `jac` the difference quotient along `var`; `eval(s, out)` writes
    /// the rows at a step `s` along it, `base` holds them at the point itself. Entries too
    /// small to matter are left out.
    fn push(
        self,
        jac: &mut Jac,
        var: usize,
        base: &[f64],
        mut eval: impl FnMut(f64, &mut Vec<f64>),
    ) {
        let (mut hi, mut lo) = (Vec::new(), Vec::new());
        let (h, lo_ref) = match self {
            Differences::Forward(h) => {
                eval(h, &mut hi);
                (h, base)
            }
            Differences::Central(h) => {
                eval(h, &mut hi);
                eval(-h, &mut lo);
                (h, &lo[..])
            }
        };
        let span = match self {
            Differences::Forward(_) => h,
            Differences::Central(_) => 2.0 * h,
        };
        for (r, (&o, &b)) in hi.iter().zip(lo_ref).enumerate() {
            let d = (o - b) / span;
            if d.abs() > 1e-9 {
                jac[r].push((var, d));
            }
        }
    }
}

impl Problem<'_> {
    /// Gradients of interval `k`'s rows and of knot `k`'s centroidal-map rows by differences:
    /// the configuration directions of knot `k` recompute its kinematics, the others reuse
    /// `ki`.
    pub(super) fn interval_differences(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        (base, map_base): (&[f64], &[f64]),
        scheme: Differences,
    ) -> (Jac, Jac) {
        let model = self.kin.model;
        let nv = model.nv;
        let (qi, qj) = (&st.kin.q[k], &st.kin.q[k + 1]);
        let mut diff = vec![0.0; nv];
        robots::config::difference(model, qi, qj, &mut diff);
        let mut ki = self.empty_kin(k);
        self.kinematics(qi, k, None, ws, &mut ki);
        let mut jac: Jac = vec![Vec::new(); base.len()];
        let mut map_jac: Jac = vec![Vec::new(); 6];
        let mut q = vec![0.0; model.nq];
        let mut e = vec![0.0; nv];
        let mut dd = vec![0.0; nv];
        let mut kp = self.empty_kin(k);
        for j in 0..nv {
            let var = self.kin.vars.robot(k, j);
            let mut at_knot = |s: f64, out: &mut Vec<f64>, map: bool| {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = s;
                robots::config::integrate(model, qi, &e, &mut q);
                robots::config::difference(model, &q, qj, &mut dd);
                self.kinematics(&q, k, None, ws, &mut kp);
                if map {
                    self.map_residual(st, k, &kp, out);
                } else {
                    self.interval(st, k, &dd, &kp, out);
                }
            };
            scheme.push(&mut jac, var, base, |s, out| at_knot(s, out, false));
            scheme.push(&mut map_jac, var, map_base, |s, out| at_knot(s, out, true));
            // Knot k + 1's configuration enters through the difference alone.
            scheme.push(&mut jac, self.kin.vars.robot(k + 1, j), base, |s, out| {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = s;
                robots::config::integrate(model, qj, &e, &mut q);
                robots::config::difference(model, qi, &q, &mut dd);
                self.interval(st, k, &dd, &ki, out);
            });
        }
        // The other local variables: the kinematics do not move.
        let mut t = st.clone();
        let ns = self.kin.movables.len();
        let mut local: Vec<usize> = Vec::new();
        for kk in [k, k + 1] {
            local.extend((0..nv).map(|j| self.v_var(kk, j)));
            local.extend((0..6).map(|r| self.h_var(kk, r)));
            for s in 0..ns {
                local.extend((0..4).map(|d| self.kin.vars.object(kk, s, d)));
                local.extend((0..4).map(|d| self.w_var(kk, s, d)));
            }
        }
        local.extend((0..nv).map(|j| self.a_var(k, j)));
        for fp in &self.forces[k] {
            local.extend(fp.offset..fp.offset + 3);
        }
        local.push(self.t_var(self.kin.layout.knots[k].mode));
        for var in local {
            scheme.push(&mut jac, var, base, |s, out| {
                self.nudge(&mut t, k, var, s);
                self.interval(&t, k, &diff, &ki, out);
                self.nudge(&mut t, k, var, -s);
            });
        }
        // The map is linear in v and h.
        self.map_linear_part(k, &ki, &mut map_jac);
        (jac, map_jac)
    }

    /// Gradients of the centroidal-map rows of knot `k` (alone, the last knot) by differences.
    pub(super) fn map_differences(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        base: &[f64],
        scheme: Differences,
    ) -> Jac {
        let model = self.kin.model;
        let mut kl = self.empty_kin(k);
        let mut jac: Jac = vec![Vec::new(); 6];
        let mut q = vec![0.0; model.nq];
        let mut e = vec![0.0; model.nv];
        for j in 0..model.nv {
            scheme.push(&mut jac, self.kin.vars.robot(k, j), base, |s, out| {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = s;
                robots::config::integrate(model, &st.kin.q[k], &e, &mut q);
                self.kinematics(&q, k, None, ws, &mut kl);
                self.map_residual(st, k, &kl, out);
            });
        }
        self.kinematics(&st.kin.q[k], k, None, ws, &mut kl);
        self.map_linear_part(k, &kl, &mut jac);
        jac
    }

    /// Gradients of interval `k`'s sticking rows by differences over the interval's variables.
    pub(super) fn sticking_differences(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        scheme: Differences,
    ) -> Jac {
        let model = self.kin.model;
        let nv = model.nv;
        let mut base = Vec::new();
        self.sticking_residual(st, k, ws, &mut base);
        let base = &base[..];
        let mut jac: Jac = vec![Vec::new(); base.len()];
        let mut t = st.clone();
        let mut e = vec![0.0; nv];
        for j in 0..nv {
            scheme.push(&mut jac, self.kin.vars.robot(k, j), base, |s, out| {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = s;
                robots::config::integrate(model, &st.kin.q[k], &e, &mut t.kin.q[k]);
                self.sticking_residual(&t, k, ws, out);
            });
        }
        t.kin.q[k].copy_from_slice(&st.kin.q[k]);
        let mut local: Vec<usize> = (0..nv)
            .flat_map(|j| [self.v_var(k, j), self.a_var(k, j)])
            .collect();
        local.push(self.t_var(self.kin.layout.knots[k].mode));
        for s in self.sticking_holders(k) {
            for d in 0..4 {
                local.extend([
                    self.kin.vars.object(k, s, d),
                    self.w_var(k, s, d),
                    self.w_var(k + 1, s, d),
                ]);
            }
        }
        for var in local {
            scheme.push(&mut jac, var, base, |s, out| {
                self.nudge(&mut t, k, var, s);
                self.sticking_residual(&t, k, ws, out);
                self.nudge(&mut t, k, var, -s);
            });
        }
        jac
    }

    /// Adds `h` to variable `var` (one of interval `k`'s non-configuration variables).
    fn nudge(&self, st: &mut State, k: usize, var: usize, h: f64) {
        let nv = self.kin.model.nv;
        if var >= self.dur_offset {
            st.t[var - self.dur_offset] += h;
        } else if var >= self.dyn_offset + self.dyn_stride * self.knots() {
            for kk in [k, k + 1].into_iter().filter(|&kk| kk < self.knots()) {
                for (i, fp) in self.forces[kk].iter().enumerate() {
                    if (fp.offset..fp.offset + 3).contains(&var) {
                        st.f[kk][i][var - fp.offset] += h;
                        return;
                    }
                }
            }
        } else if var >= self.dyn_offset {
            let rel = var - self.dyn_offset;
            let (kk, j) = (rel / self.dyn_stride, rel % self.dyn_stride);
            if j < nv {
                st.v[kk][j] += h;
            } else if j < 2 * nv {
                st.a[kk][j - nv] += h;
            } else if j < 2 * nv + 6 {
                st.h[kk][j - 2 * nv] += h;
            } else {
                let x = j - 2 * nv - 6;
                st.w[kk][x / 4][x % 4] += h;
            }
        } else {
            let stride = self.kin.vars.stride;
            let (kk, j) = (var / stride, var % stride);
            let x = j - nv;
            st.kin.obj[kk][x / 4][x % 4] += h;
        }
    }
}
