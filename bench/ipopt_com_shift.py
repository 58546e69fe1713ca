#!/usr/bin/env python3
"""The double-support CoM shift solved by CasADi + IPOPT beside the project's SQP.

The Rust side (`solver/examples/com_shift.rs`, problem in `solver/src/com_shift.rs`) solves the
problem and writes it as JSON: the robot model as the project loads it, the settings, the warm
start, a kinematics check point and its own solution. This script rebuilds the same problem
symbolically (same variables in the same order, same rows, same cost), checks that it agrees
with the Rust kinematics at the check point and with the Rust objective and violation at the
Rust solution, solves it with IPOPT from the same warm start and prints both objectives and
both times.

    pip install casadi numpy
    python3 bench/ipopt_com_shift.py              # builds and runs the Rust side (release)
    python3 bench/ipopt_com_shift.py --json F     # reads a JSON the Rust side wrote
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

# One core, as the Rust side: MUMPS and its BLAS would otherwise start threads.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

NQ = 35
CORNERS = 8
STRIDE = NQ + NQ + 3 * CORNERS + NQ
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rpy_to_matrix(r, p, y):
    sr, cr, sp, cp, sy, cy = ca.sin(r), ca.cos(r), ca.sin(p), ca.cos(p), ca.sin(y), ca.cos(y)
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )


def axis_angle(axis, t):
    k = np.asarray(axis, dtype=float)
    kx = ca.DM([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return ca.DM.eye(3) + ca.sin(t) * kx + (1 - ca.cos(t)) * (kx @ kx)


def knot_function(model):
    """CasADi function (x, v) -> the 45 knot values of the Rust side."""
    x = ca.SX.sym("x", NQ)
    v = ca.SX.sym("v", NQ)
    rots = [rpy_to_matrix(x[3], x[4], x[5])]
    poss = [x[0:3]]
    for j, jt in enumerate(model["joints"]):
        if not jt["revolute"]:
            raise SystemExit("only revolute joints are modelled here")
        par = jt["parent"]
        place = ca.DM(jt["rot"])
        rots.append(rots[par] @ place @ axis_angle(jt["axis"], x[6 + j]))
        poss.append(rots[par] @ ca.DM(jt["trans"]) + poss[par])
    mass = model["mass"]
    coms = []
    for b, body in enumerate(model["bodies"]):
        coms.append(rots[b] @ ca.DM(body["com"]) + poss[b])
    com = sum(body["mass"] * c for body, c in zip(model["bodies"], coms)) / mass
    out = []
    corners = []
    sole_rows = []
    for sole in model["soles"]:
        rb, pb = rots[sole["body"]], poss[sole["body"]]
        rs = rb @ ca.DM(sole["rot"])
        ps = rb @ ca.DM(sole["trans"]) + pb
        hx, hy = sole["half_extents"]
        for sx, sy in [(-hx, -hy), (-hx, hy), (hx, -hy), (hx, hy)]:
            corners.append(rs @ ca.DM([sx, sy, 0.0]) + ps)
        sole_rows += [ps, ca.vertcat(rs[2, 0], rs[2, 1], rs[1, 0])]
    out += corners + [com] + sole_rows
    lin = ca.SX.zeros(3)
    ang = ca.SX.zeros(3)
    for b, body in enumerate(model["bodies"]):
        m = body["mass"]
        cdot = ca.jtimes(coms[b], x, v)
        rdot = ca.jtimes(ca.vec(rots[b]), x, v)
        rdot = ca.reshape(rdot, 3, 3)
        w = rdot @ rots[b].T
        omega = ca.vertcat(w[2, 1], w[0, 2], w[1, 0])
        inertia = rots[b] @ ca.DM(body["inertia"]) @ rots[b].T
        lin += m * cdot
        ang += inertia @ omega + m * ca.cross(coms[b] - com, cdot)
    out += [lin / mass, ang / mass]
    return ca.Function("knot", [x, v], [ca.vertcat(*out)])


def build(doc):
    """The NLP in the Rust variable order: (X, objective, equality rows, inequality rows)."""
    model, s = doc["model"], doc["settings"]
    n_int, dt, g0 = s["intervals"], s["dt"], s["gravity"]
    knots = n_int + 1
    n = n_int * STRIDE + 2 * NQ
    X = ca.SX.sym("X", n)
    qv = lambda k: X[k * STRIDE : k * STRIDE + NQ]
    vv = lambda k: X[k * STRIDE + NQ : k * STRIDE + 2 * NQ]
    fv = lambda k: X[k * STRIDE + 2 * NQ : k * STRIDE + 2 * NQ + 3 * CORNERS]
    av = lambda k: X[k * STRIDE + 2 * NQ + 3 * CORNERS : (k + 1) * STRIDE]
    knot = knot_function(model)
    vals = [knot(qv(k), vv(k)) for k in range(knots)]
    start = ca.DM(doc["start"])
    start_vals = knot(start, ca.DM.zeros(NQ))
    eq, ineq = [], []
    eq += [qv(0) - start, vv(0)]
    for k in range(n_int):
        eq.append(qv(k + 1) - qv(k) - dt * vv(k) - 0.5 * dt * dt * av(k))
        eq.append(vv(k + 1) - vv(k) - dt * av(k))
        c = vals[k][24:27]
        f = fv(k)
        force = ca.DM([0, 0, -1.0])
        torque = ca.SX.zeros(3)
        for p in range(CORNERS):
            fp = f[3 * p : 3 * p + 3]
            force = force + fp
            torque += ca.cross(vals[k][3 * p : 3 * p + 3] - c, fp)
        eq.append(vals[k + 1][39:45] - vals[k][39:45] - dt * g0 * ca.vertcat(force, torque))
        mu = s["mu"]
        for p in range(CORNERS):
            fx, fy, fz = f[3 * p], f[3 * p + 1], f[3 * p + 2]
            ineq += [mu * fz + fx, mu * fz - fx, mu * fz + fy, mu * fz - fy, fz]
    for k in range(1, knots):
        eq.append(vals[k][27:39] - start_vals[27:39])
    eq.append(vv(n_int))
    eq.append(vals[n_int][24:26] - ca.DM(doc["target"]))
    J = 0
    for k in range(n_int - 1):
        J += 0.5 * s["w_jerk"] * dt * ca.sumsqr((av(k + 1) - av(k)) / dt)
    for k in range(1, knots):
        J += 0.5 * s["w_posture"] * dt * ca.sumsqr(qv(k)[6:] - start[6:])
    for k in range(n_int):
        J += 0.5 * s["w_force"] * dt * ca.sumsqr(fv(k))
    lbx = -np.inf * np.ones(n)
    ubx = np.inf * np.ones(n)
    for k in range(knots):
        for j, jt in enumerate(model["joints"]):
            lbx[k * STRIDE + 6 + j] = jt["lower"]
            ubx[k * STRIDE + 6 + j] = jt["upper"]
    return X, J, ca.vertcat(*eq), ca.vertcat(*ineq), lbx, ubx, knot


class Recorder(ca.Callback):
    """IPOPT's iterates with their wall time (CasADi's iteration_callback)."""

    def __init__(self, nx, ng):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.log = []
        self.construct("recorder", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        out = dict(zip(ca.nlpsol_out(), arg))
        x = np.asarray(out["x"]).ravel().copy()
        self.log.append((time.perf_counter(), float(out["f"]), np.asarray(out["g"]).ravel().copy(), x))
        return [0]


def violation(fe, fi, x, lbx, ubx):
    e = np.abs(np.asarray(fe(x)).ravel()).max()
    i = max(0.0, -np.asarray(fi(x)).ravel().min())
    b = max(0.0, (lbx - x).max(), (x - ubx).max())
    return max(e, i, b)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="a JSON written by the Rust example (else it is run)")
    ap.add_argument("--tol", type=float, default=1e-8, help="IPOPT's tol")
    ap.add_argument("rust_args", nargs="*", help="arguments for the Rust example (after --)")
    ap.add_argument("--summary", help="also write the figures to this JSON file")
    ap.add_argument("--from-sqp", action="store_true",
                    help="start IPOPT at the SQP's solution (how far it is from IPOPT's optimum)")
    args = ap.parse_args()
    path = args.json
    if path is None:
        path = os.path.join(tempfile.mkdtemp(), "com_shift.json")
        cmd = ["cargo", "run", "--quiet", "--release", "-p", "solver", "--example", "com_shift", "--", path]
        cmd += args.rust_args
        subprocess.run(cmd, cwd=ROOT, check=True)
    with open(path) as fh:
        doc = json.load(fh)
    t0 = time.perf_counter()
    X, J, Ge, Gi, lbx, ubx, knot = build(doc)
    fj = ca.Function("J", [X], [J])
    fe = ca.Function("ge", [X], [Ge])
    fi = ca.Function("gi", [X], [Gi])
    ours = doc["sqp"]
    xo = np.asarray(ours["x"])
    # The same problem: the kinematics at the check point, the objective and the violation at
    # the Rust solution.
    chk = doc["check"]
    kin_err = np.abs(np.asarray(knot(chk["x"], chk["v"])).ravel() - np.asarray(chk["values"])).max()
    j_ours = float(fj(xo))
    viol_ours = violation(fe, fi, xo, lbx, ubx)
    nlp = {"x": X, "f": J, "g": ca.vertcat(Ge, Gi)}
    ne, ni = Ge.shape[0], Gi.shape[0]
    ipopt = {
        "tol": args.tol,
        # IPOPT's "acceptable" exit stopped one-threaded runs 1.7e-4 above the SQP's
        # objective; the comparison is at equal objective, so it converges to `tol`.
        "acceptable_iter": int(os.environ.get("IPOPT_ACCEPTABLE_ITER", "0")),
        # The SQP scales its cost to order one near feasibility; IPOPT gets the same.
        "obj_scaling_factor": 1.0 / max(float(fj(np.asarray(doc["initial"]))), 1e-12)
        if os.environ.get("IPOPT_OBJ_SCALE", "1") == "1" else 1.0,
        "print_level": int(os.environ.get("IPOPT_PRINT", "0")),
        "max_iter": int(os.environ.get("IPOPT_MAX_ITER", "3000")),
        "print_timing_statistics": os.environ.get("IPOPT_TIMING", "no"),
    }
    recorder = Recorder(X.shape[0], ne + ni)
    opts = {"ipopt": ipopt, "print_time": False, "iteration_callback": recorder}
    solver = ca.nlpsol("ipopt", "ipopt", nlp, opts)
    setup = time.perf_counter() - t0
    lbg = np.concatenate([np.zeros(ne), np.zeros(ni)])
    ubg = np.concatenate([np.zeros(ne), np.inf * np.ones(ni)])
    t1 = time.perf_counter()
    x0 = xo if args.from_sqp else np.asarray(doc["initial"])
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall = time.perf_counter() - t1
    st = solver.stats()
    xi = np.asarray(sol["x"]).ravel()
    j_ipopt = float(sol["f"])
    viol_ipopt = violation(fe, fi, xi, lbx, ubx)
    knots = doc["settings"]["intervals"] + 1
    # IPOPT at equal objective: its first iterate as feasible as the SQP's end (or 1e-6) with
    # an objective within 1e-4 of the SQP's.
    reach = None
    feas = max(ours["max_violation"], 1e-6)
    for it, (t, f, gv, xv) in enumerate(recorder.log):
        viol = max(np.abs(gv[:ne]).max(), max(0.0, -gv[ne:].min()), (lbx - xv).max(), (xv - ubx).max())
        if viol <= feas and f <= ours["objective"] * (1 + 1e-4):
            reach = (it, t - t1, f)
            break
    it_i = st["iter_count"]
    it_o = ours["iterations"]
    t_o = ours["solve_time_s"]
    print(f"problem: {knots} knots, {X.shape[0]} variables, {ne} equality and {ni} inequality rows")
    print(f"same problem: knot values at the check point differ by {kin_err:.1e}; at the SQP's solution "
          f"CasADi gives objective {j_ours:.6e} (Rust {ours['objective']:.6e}) and violation "
          f"{viol_ours:.2e} (Rust {ours['max_violation']:.2e})")
    print(f"{'solver':<10} {'status':<28} {'iter':>5} {'objective':>13} {'violation':>10} {'time s':>8} {'ms/knot-iter':>13}")
    print(f"{'sqp':<10} {ours['status']:<28} {it_o:>5} {ours['objective']:>13.6e} {ours['max_violation']:>10.2e} "
          f"{t_o:>8.3f} {1e3 * t_o / (knots * max(it_o, 1)):>13.3f}")
    print(f"{'ipopt':<10} {st['return_status']:<28} {it_i:>5} {j_ipopt:>13.6e} {viol_ipopt:>10.2e} "
          f"{wall:>8.3f} {1e3 * wall / (knots * max(it_i, 1)):>13.3f}")
    parts = {k[7:]: v for k, v in st.items() if k.startswith("t_wall_") and isinstance(v, float)}
    print("IPOPT wall time by part (s): " + ", ".join(f"{k} {v:.3f}" for k, v in sorted(parts.items())))
    if reach:
        it, t, f = reach
        print(f"IPOPT reaches the SQP's objective (within 1e-4, violation <= {feas:.0e}) at iteration "
              f"{it}, {t:.3f} s: {t / t_o:.2f}x the SQP's time")
    else:
        print("IPOPT never reaches the SQP's objective within 1e-4")
    print(f"IPOPT setup (CasADi graph, exact Hessian): {setup:.2f} s, not counted above")
    rel = abs(ours["objective"] - j_ipopt) / max(abs(j_ipopt), 1e-300)
    print(f"objective gap (sqp - ipopt) / ipopt: {(ours['objective'] - j_ipopt) / j_ipopt:+.3e} "
          f"(target |gap| <= 1e-4: {'met' if rel <= 1e-4 else 'not met'})")
    print(f"SQP QPs answered by their predicted active set: {ours.get('active_set_qps', 0)} of {ours.get('qps', it_o)}")
    print(f"time per plan ipopt / sqp: {wall / t_o:.2f}x; per knot: {wall / t_o:.2f}x (same knots; "
          f"target >= 10x at equal objective: {'met' if wall / t_o >= 10 and rel <= 1e-4 else 'not met'})")
    if args.summary:
        with open(args.summary, "w") as fh:
            json.dump({
                "knot_error": kin_err,
                "sqp": {"objective": ours["objective"], "objective_casadi": j_ours,
                        "violation": ours["max_violation"], "violation_casadi": viol_ours,
                        "iterations": it_o, "time_s": t_o},
                "ipopt": {"status": st["return_status"], "objective": j_ipopt,
                          "violation": viol_ipopt, "iterations": it_i, "time_s": wall},
            }, fh)
    if kin_err > 1e-9 or abs(j_ours - ours["objective"]) > 1e-9 * (1 + abs(j_ours)):
        print("the two formulations disagree", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
