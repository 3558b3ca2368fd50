"""S3 at rtol 1e-9 / atol 1e-11: closedchain against the straightforward baseline.

Both run in this one process, side by side, on the same machine:

* **ours**: :func:`closedchain.simulation.simulate.simulate` (``'paper'``,
  DOP853 -- the same method as the baseline, not the CVODES default: this is
  the per-evaluation comparison; ``work_precision.py`` compares the defaults --
  rtol 1e-9, atol 1e-11) with a closed loop built beforehand (the
  warm-up build: model, CDA, feedback, controller, compiled C), so only the run
  is timed; ``wall_time_s`` is the integration alone (summary.json's figure);
* **baseline**: :mod:`baseline` (sympy-lambdified matrices, numpy ``inv`` and
  ``solve`` at every call), integrated with the same method, tolerances and
  breakpoints.

Printed: wall time of the integration, nfev, microseconds per RHS evaluation
(integration wall time / nfev, i.e. including solve_ivp's own work), the time
of one isolated RHS call, the ratio ours / baseline, and the agreement of the
two trajectories (max |q_ours - q_base|, |dq|, |tau|, |F| at the common 1 ms
samples).  Each run is repeated ``--repeat`` times (default 3) and the best is
reported.  Exit status 1 if the trajectories disagree by more than 1e-6 rad.

    cd /work/main && PYTHONPATH=src .venv/bin/python benchmarks/bench_s3.py
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import baseline  # noqa: E402

from closedchain.params import default_parameters  # noqa: E402
from closedchain.simulation.simulate import (  # noqa: E402
    build_closed_loop,
    robot_outputs,
    simulate,
)

RTOL, ATOL = 1e-9, 1e-11


def per_call_us(fn, n: int = 2000) -> float:
    """Best-of-5 mean time of one call of ``fn()``, in microseconds."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return 1e6 * best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each (best is reported)")
    ap.add_argument("--cse", action="store_true",
                    help="lambdify the baseline with common-subexpression elimination")
    args = ap.parse_args(argv)
    params = default_parameters()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")

    # ---------------------------------------------------------------- ours
    t0 = time.perf_counter()
    cl = build_closed_loop(params, controller_outputs=robot_outputs(params))
    build_ours = time.perf_counter() - t0
    ours, ours_e2e = None, float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        r = simulate("paper", params, method="DOP853", rtol=RTOL, atol=ATOL, closed_loop=cl)
        ours_e2e = min(ours_e2e, time.perf_counter() - t0)
        if ours is None or r.stats["wall_time_s"] < ours.stats["wall_time_s"]:
            ours = r
    # ------------------------------------------------------------ baseline
    t0 = time.perf_counter()
    bm = baseline.build_baseline(params, cse=args.cse)
    build_base = time.perf_counter() - t0
    base, base_e2e = None, float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        b = baseline.simulate_s3(bm, rtol=RTOL, atol=ATOL)
        base_e2e = min(base_e2e, time.perf_counter() - t0)
        if base is None or b["wall_time_s"] < base["wall_time_s"]:
            base = b

    # ------------------------------------------------ isolated RHS call time
    x_test = base["x"][len(base["t"]) // 3]
    t_test = float(base["t"][len(base["t"]) // 3])
    ref = base["loop"].ref
    w = np.zeros(cl.controller.n_reference)

    def ours_call():
        y, dy, ddy = ref(t_test)
        w[0], w[1], w[2], w[3], w[4], w[5], w[6] = y[0], dy[0], ddy[0], y[1], dy[1], ddy[1], 0.0
        return cl.rhs(x_test, w)

    loop = base["loop"]
    xd_ours = ours_call()
    xd_base = loop.rhs(t_test, x_test, 0.0)
    call_ours = per_call_us(ours_call)
    call_base = per_call_us(lambda: loop.rhs(t_test, x_test, 0.0), n=500)

    # ------------------------------------------------------------- report
    so, wb = ours.stats, base["wall_time_s"]
    wo = so["wall_time_s"]
    print(f"\nS3 'paper', DOP853, rtol {RTOL:g}, atol {ATOL:g}, best of {args.repeat}"
          f"{', baseline lambdified with cse' if args.cse else ''}")
    print(f"{'':28s}{'ours':>12s}{'baseline':>12s}{'ratio':>10s}")
    rows = [
        ("build, warm cache (s)", build_ours, build_base),
        ("integration wall time (s)", wo, wb),
        ("simulate() end to end (s)", ours_e2e, base_e2e),
        ("nfev", so["n_rhs_evaluations"], base["nfev"]),
        ("us per RHS evaluation", so["us_per_rhs_evaluation"], base["us_per_rhs"]),
        ("us per isolated RHS call", call_ours, call_base),
    ]
    for name, a, b in rows:
        fa = f"{a:12d}" if isinstance(a, int) else f"{a:12.4g}"
        fb = f"{b:12d}" if isinstance(b, int) else f"{b:12.4g}"
        print(f"{name:28s}{fa}{fb}{a / b:10.3f}")
    print(f"ratio ours/baseline (integration wall time): {wo / wb:.3f} "
          f"(target: well under 0.5)")

    # -------------------------------------------------------- agreement
    key_o = np.round(ours.t * 1e6).astype(np.int64)
    key_b = np.round(base["t"] * 1e6).astype(np.int64)
    common, io, ib = np.intersect1d(key_o, key_b, return_indices=True)
    d_x0 = np.max(np.abs(ours.x[0] - base["x0"]))
    d_q = np.max(np.abs(ours.q[io] - base["x"][ib, :6]))
    d_dq = np.max(np.abs(ours.dq[io] - base["x"][ib, 6:]))
    d_tau = np.max(np.abs(ours.tau[io] - base["tau"][ib]))
    d_F = np.max(np.abs(ours.F[io] - base["F"][ib]))
    d_c = np.max(np.abs(ours.c[io] - base["c"][ib]))
    d_rhs = np.max(np.abs(xd_ours - xd_base)) / np.max(np.abs(xd_base))
    print(f"\nagreement at {common.size} common samples (t = 0 ... {common[-1] * 1e-6:g} s):")
    print(f"  start state      max |x0_ours - x0_base|   = {d_x0:.2e}")
    print(f"  one RHS call     max |xdot diff| / |xdot|  = {d_rhs:.2e}")
    print(f"  joint angles     max |q_ours - q_base|     = {d_q:.2e} rad")
    print(f"  joint rates      max |dq_ours - dq_base|   = {d_dq:.2e} rad/s")
    print(f"  torques          max |tau_ours - tau_base| = {d_tau:.2e} N m")
    print(f"  joint forces     max |F_ours - F_base|     = {d_F:.2e} N")
    print(f"  residuals        max |c_ours - c_base|     = {d_c:.2e} m")
    print(f"  breakpoints      ours {[round(v, 6) for v in ours.settings['breakpoints']]}")
    print(f"                   base {[round(v, 6) for v in base['breakpoints']]}")
    ok = common.size == ours.t.size == base["t"].size and d_q < 1e-6 and d_x0 < 1e-12
    print("trajectories agree" if ok else "TRAJECTORIES DISAGREE")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
