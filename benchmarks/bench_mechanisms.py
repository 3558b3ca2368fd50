"""Build time and right-hand-side cost of sympy-built mechanisms against the robot.

For each mechanism (a gallery example, or the robot with as many arms as give
a similar state size) this prints

* the build time cold (empty cache: sympy's Kane equations, CasADi graphs, the
  constraint dynamics algorithm, the feedback, C compilation) and warm (a
  second process on the same cache), each in a fresh subprocess;
* the time of one call of the compiled closed-loop right-hand side (bound,
  native), the best of 5 x 20000 calls;
* the default run: integration wall time, nfev and us per evaluation.

Usage: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_mechanisms.py [names...]``
(names from: four_bar, slider_crank, knife_edge, parallelogram, delta,
planar_3rrr, planar_4rrr, robot2, robot3, robot4).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
name = sys.argv[1]
import numpy as np
import closedchain as cc
from closedchain.simulation.core import build_closed_loop_for
t1 = time.perf_counter()
if name.startswith("robot"):
    mech = cc.robot_mechanism(cc.default_parameters(int(name[5:])))
    x0 = mech.default_state
    ctrl = None
else:
    from closedchain.examples import load_example
    ex = load_example(name)
    mech = ex.mechanism()
    x0 = np.r_[ex.start(mech)]
    ctrl = ex.controller(mech) if hasattr(ex, "controller") else None
t2 = time.perf_counter()
cl = build_closed_loop_for(mech, x0, controller=ctrl)
t3 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "mechanism": t2 - t1, "closed_loop": t3 - t2,
                  "state_dim": int(x0.size), "n_constraints": mech.n_constraints}))
"""

TIMING = r"""
import json, sys, time
import numpy as np
import closedchain as cc
from closedchain.simulation.core import build_closed_loop_for
name = sys.argv[1]
if name.startswith("robot"):
    n = int(name[5:])
    mech = cc.robot_mechanism(cc.default_parameters(n))
    x0 = mech.default_state
    cl = build_closed_loop_for(mech, x0)
    drive = np.zeros(cl.drive_size)
    t = time.perf_counter()
    scen = {2: "torque", 3: "torque", 4: "torque"}[n]
    run = cc.simulate(scen, cc.default_parameters(n))
    stats = run.stats
else:
    from closedchain.examples import load_example
    ex = load_example(name)
    mech = ex.mechanism()
    x0 = np.r_[ex.start(mech)]
    ctrl = ex.controller(mech) if hasattr(ex, "controller") else None
    cl = build_closed_loop_for(mech, x0, controller=ctrl)
    drive = np.zeros(cl.drive_size)
    if ctrl is not None:
        from closedchain.simulation.drive import ReferenceDrive
        drive = ReferenceDrive(cl.tracking)(0.0).copy()
    stats = ex.run(mech).stats
best = 1e9
for _ in range(5):
    t = time.perf_counter()
    for _ in range(20000):
        cl.rhs(x0, drive)
    best = min(best, (time.perf_counter() - t) / 20000)
print(json.dumps({"rhs_us": best * 1e6, "wall_time_s": stats["wall_time_s"],
                  "nfev": stats["n_rhs_evaluations"],
                  "us_per_eval": stats["us_per_rhs_evaluation"]}))
"""


def child(code: str, name: str, cache: str) -> dict:
    env = dict(os.environ, CLOSEDCHAIN_CACHE=cache, MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, "-c", code, name], capture_output=True, text=True,
                         env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(names: list[str]) -> None:
    print(f"{'mechanism':<14}{'state':>6}{'closures':>9}{'cold build s':>13}{'warm build s':>13}"
          f"{'rhs us':>8}{'run wall s':>11}{'nfev':>7}{'us/eval':>8}")
    for name in names:
        with tempfile.TemporaryDirectory() as cache:
            cold = child(CHILD, name, cache)
            warm = child(CHILD, name, cache)
            timing = child(TIMING, name, cache)
        cb = cold["mechanism"] + cold["closed_loop"]
        wb = warm["mechanism"] + warm["closed_loop"]
        print(f"{name:<14}{cold['state_dim']:>6}{cold['n_constraints']:>9}{cb:>13.2f}"
              f"{wb:>13.2f}{timing['rhs_us']:>8.2f}{timing['wall_time_s']:>11.3f}"
              f"{timing['nfev']:>7}{timing['us_per_eval']:>8.1f}")
        sys.stdout.flush()


if __name__ == "__main__":
    t0 = time.perf_counter()
    main(sys.argv[1:] or ["four_bar", "robot2", "delta", "robot3", "planar_3rrr", "robot4",
                          "planar_4rrr"])
    print(f"({time.perf_counter() - t0:.0f} s)")
