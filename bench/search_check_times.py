#!/usr/bin/env python3
"""The kinematic check's time over the plans a search proposes, not only the fixtures.

`cargo bench -p solver --bench ik` times the check on the reference and intent-skipping
fixture plans. A search evaluates whatever its backend proposes, many plans that fail
somewhere among them, and an infeasible plan takes the check's slow path (the pass, the
whole-plan solve, the bisection). This script runs one builtin-backend search per default
benchmark task, one evaluation at a time on one core, to `--stage ik`, and prints the
distribution of the evaluation times it recorded per node (program, rules and check;
repeats of an evaluated program are left out).

    python3 bench/search_check_times.py               # builds the release binary first
    python3 bench/search_check_times.py --budget 8 --bin target/release/motiondisco
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def percentile(xs, p):
    """The value at fraction `p` of the sorted `xs` (nearest rank)."""
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))]


def row(name, times, feasible):
    over = sum(1 for t in times if t > 1.0)
    return (
        f"{name:52s} {len(times):5d} {feasible:8d} {statistics.median(times):8.2f} "
        f"{percentile(times, 0.9):8.2f} {max(times):8.2f} {over:6d} {sum(times):8.1f}"
    )


def main():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", help="motiondisco binary (default: build and use the release one)")
    ap.add_argument("--budget", type=int, default=16, help="evaluated children per search")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--task", action="append", help="a task id (default: the eight default ones)")
    ap.add_argument("--keep", help="write the searches under this directory and keep them")
    args = ap.parse_args()

    binary = args.bin
    if binary is None:
        subprocess.run(
            ["cargo", "build", "--release", "--bin", "motiondisco"], cwd=here, check=True
        )
        binary = os.path.join(here, "target", "release", "motiondisco")
    # One core, as the check's bench: the evaluations run one at a time anyway.
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    tasks = args.task
    if not tasks:
        listed = json.loads(subprocess.run(
            [binary, "tasks", "--json"], check=True, capture_output=True, text=True
        ).stdout)
        tasks = [t["id"] for t in listed["tasks"] if t["variation"] == "default"]

    out = args.keep or tempfile.mkdtemp(prefix="search_check_times.")
    print(f"{'task':52s} {'nodes':>5s} {'feasible':>8s} {'median':>8s} {'p90':>8s} "
          f"{'max':>8s} {'>1 s':>6s} {'sum':>8s}   (evaluation s)")
    every = []
    every_feasible = 0
    for task in tasks:
        d = os.path.join(out, task.replace("/", "."))
        t0 = time.monotonic()
        done = subprocess.run(
            [binary, "search", task, "--backend", "builtin", "--budget", str(args.budget),
             "--seed", str(args.seed), "--workers", "1", "--batch", "1", "--stage", "ik",
             "--out", d, "--json"],
            capture_output=True, text=True,
        )
        if done.returncode != 0:
            sys.exit(f"search of {task} failed (exit {done.returncode}):\n{done.stderr}")
        wall = time.monotonic() - t0
        (state_file,) = [os.path.join(d, "searches", f)
                         for f in os.listdir(os.path.join(d, "searches"))]
        with open(state_file) as f:
            nodes = json.load(f)["state"]["tree"]["nodes"]
        evaluated = [n for n in nodes if n.get("repeat_of") is None]
        times = [n["clock"]["eval_s"] for n in evaluated]
        feasible = sum(1 for n in evaluated if n["feasible"])
        every += times
        every_feasible += feasible
        print(row(task, times, feasible) + f"   search {wall:.0f} s", flush=True)
    print(row("all", every, every_feasible))
    if not args.keep:
        shutil.rmtree(out)


if __name__ == "__main__":
    main()
