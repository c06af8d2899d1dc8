"""The compiled kernels of several checkouts, per law, alternating in one run (issue 18).

Each source tree (e.g. ``git archive 1220fa9 | tar -x -C /tmp/old``) runs in its own worker
process (``PYTHONPATH`` = the tree), one after the other, ``--rounds`` times, so that a load
spike on the shared machine hits every version alike; each worker times every law once on one
engine thread by thread CPU time (``time.thread_time``) and the best of the rounds is kept.
Cases: Kanayama (per-robot gains), PDC (``make_controller("pdc")``), paper-literal (random rule
gains) and a user law re-implementing Kanayama (``custom_law``, where the tree has it) on 1,000
robots, vectorised and scalar kernels, full loop, ``record="metrics"``. Prints ns per
robot-step and the vector/scalar ratio; asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_versions.py TREE [TREE ...] [--rounds N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

WORKER = r'''
import json, math, sys, time
import numpy as np
from formation_lib.control.factory import make_controller
from formation_lib.control.kanayama import Kanayama
from formation_lib.control.literal import LiteralPdcController, LiteralSpec, literal_rules
from formation_lib.reference.curves import circle
from formation_lib.sim import engine
from formation_lib.sim.simulate import simulate

N, DT = 1000, 1e-3
T = {"vector": float(sys.argv[1]), "scalar": float(sys.argv[2])}
rng = np.random.default_rng(0)
rules = literal_rules(LiteralSpec())
laws = {"kanayama": Kanayama(np.array([2.0, 16.0, 8.0]) * rng.uniform(0.5, 2.0, (N, 3))),
        "pdc": make_controller("pdc"),
        "paper-literal": LiteralPdcController(
            rules, 0.5 * rng.standard_normal((rules.n_rules, 3, 3)))}
try:
    import formation_lib as fl

    def user(t, e_x, e_y, e_theta, v_r, w_r, p):
        return (v_r * math.cos(e_theta) + p[0] * e_x,
                w_r + v_r * (p[1] * e_y + p[2] * math.sin(e_theta)))
    laws["user"] = fl.custom_law(user, (2.0, 16.0, 8.0))
except AttributeError:
    pass
e0 = np.random.default_rng(1).uniform(-0.5, 0.5, (N, 3))
engine.MAX_THREADS = 1
out = {}
for kernel in ("vector", "scalar"):
    engine.KERNEL = kernel
    for name, ctrl in laws.items():
        simulate(circle(radius=np.full(N, 2.0)), ctrl, t_final=0.01, initial_error=e0,
                 engine="numba", record="metrics")  # compiled or loaded
        t0 = time.thread_time()
        simulate(circle(radius=np.full(N, 2.0)), ctrl, t_final=T[kernel], initial_error=e0,
                 engine="numba", record="metrics")
        out[f"{kernel}/{name}"] = (time.thread_time() - t0) / (N * T[kernel] / DT) * 1e9
print(json.dumps(out))
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--vector-seconds", type=float, default=1.0)
    ap.add_argument("--scalar-seconds", type=float, default=0.25)
    args = ap.parse_args()
    best: dict = {}
    for _ in range(args.rounds):
        for tree in args.trees:
            env = dict(os.environ, PYTHONPATH=os.path.abspath(tree), MPLBACKEND="Agg",
                       FORMATION_LIB_COMPILE_NOTICE="0")
            proc = subprocess.run([sys.executable, "-c", WORKER, str(args.vector_seconds),
                                   str(args.scalar_seconds)], env=env, capture_output=True,
                                  text=True, cwd=os.path.abspath(tree))
            if proc.returncode:
                raise SystemExit(f"{tree}: the worker failed\n{proc.stderr[-3000:]}")
            for key, value in json.loads(proc.stdout.strip().splitlines()[-1]).items():
                best[(tree, key)] = min(best.get((tree, key), float("inf")), value)
    keys = sorted({k for _, k in best})
    print("ns per robot-step, best of", args.rounds, "(thread CPU time, 1 thread, 1,000 robots)")
    print(f"{'case':24s}" + "".join(f"{os.path.basename(t.rstrip('/'))[:14]:>16s}"
                                    for t in args.trees))
    for key in keys:
        print(f"{key:24s}" + "".join(f"{best.get((t, key), float('nan')):16.1f}"
                                     for t in args.trees))
    for t in args.trees:
        if (t, "vector/kanayama") in best and (t, "scalar/kanayama") in best:
            ratio = best[(t, "vector/kanayama")] / best[(t, "scalar/kanayama")]
            print(f"{t}: vector/scalar Kanayama {ratio:.3f}")


if __name__ == "__main__":
    main()
