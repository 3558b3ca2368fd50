"""Model build time (cold and warm), evaluation times, S1-S3 run times.

What it measures (issue 2 item 6, issue 3 item 4, issue 4 item 6):

1. **build time, cold and warm**: a fresh Python subprocess (cold imports) with
   ``CLOSEDCHAIN_CACHE`` pointing at a new, empty temporary folder times
   ``build_robot`` (sympy derivation of the arm by Lagrange, conversion to
   CasADi, assembly), ``analyze_robot`` (model + constraint dynamics algorithm
   + coupling feedback) and ``build_closed_loop`` for S3 (all that plus the
   I/O linearization and the C code generated and compiled); a second
   subprocess on the same, now filled, cache times the same (warm).
2. **one evaluation** of M, C, G_F, G_tau, c and the constraint Jacobian J at
   a state: through ``build_robot(p).numeric[...]`` (CasADi functions, called
   with numpy arrays) and through
   ``closedchain.descriptor.compile.compile_function`` (native C via ctypes,
   both the generic call and the bound hot-path closure).
3. **the coupling feedback** ``F = r11 + f1 u`` (the joint forces) and the
   closed-loop vector field ``x' = a + B r + B f u``: CasADi VM and native.
4. **S1-S3**: ``simulate(...)`` with the default method and tolerances
   (CVODES, rtol 1e-12, atol 1e-14): integration wall time, nfev, microseconds
   per RHS evaluation (best of 3, closed loop built beforehand).

    cd /work/main && PYTHONPATH=src .venv/bin/python benchmarks/bench_model.py
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import casadi as ca
import numpy as np

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from closedchain.model.robot import build_robot
from closedchain.analysis import analyze_robot
from closedchain.params import default_parameters
from closedchain.simulation.simulate import build_closed_loop, robot_outputs
t_import = time.perf_counter() - t0
p = default_parameters()
t0 = time.perf_counter(); m = build_robot(p); t_robot = time.perf_counter() - t0
sympy_imported = "sympy" in sys.modules
t0 = time.perf_counter(); analyze_robot(p, model=m); t_an = time.perf_counter() - t0
t0 = time.perf_counter()
cl = build_closed_loop(p, controller_outputs=robot_outputs(p))
t_cl = time.perf_counter() - t0
print(json.dumps({"import": t_import, "build_robot": t_robot, "cache_hit": m.cache_hit,
                  "sympy_imported": sympy_imported,
                  "analyze_after_model": t_an, "build_closed_loop_S3": t_cl,
                  "total": t_import + t_robot + t_an + t_cl}))
"""


def per_call_us(fn, n: int = 5000) -> float:
    """Best-of-5 mean time of one call of ``fn()``, in microseconds."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return 1e6 * best


def child_build(cache: str) -> dict:
    env = dict(os.environ, CLOSEDCHAIN_CACHE=cache)
    env.pop("CLOSEDCHAIN_NO_CACHE", None)
    env.pop("CLOSEDCHAIN_NO_COMPILE", None)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                         text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process"] = time.perf_counter() - t0
    return res


def main() -> int:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, CasADi {ca.__version__}")

    # ------------------------------------------------------- 1. build times
    with tempfile.TemporaryDirectory(prefix="closedchain-bench-") as cache:
        cold = child_build(cache)
        warm = child_build(cache)
    print("\n1. build time (s), fresh subprocess each; cold = empty CLOSEDCHAIN_CACHE")
    print(f"   {'':34s}{'cold':>9s}{'warm':>9s}")
    for key, label in (("import", "imports"),
                       ("build_robot", "build_robot (model, eqs. 9-14)"),
                       ("analyze_after_model", "CDA + coupling feedback"),
                       ("build_closed_loop_S3", "build_closed_loop S3 (all + C)"),
                       ("total", "sum of the above"),
                       ("process", "whole subprocess incl. start")):
        print(f"   {label:34s}{cold[key]:9.3f}{warm[key]:9.3f}")
    print(f"   arm derivation from cache: cold {cold['cache_hit']}, warm {warm['cache_hit']}; "
          f"sympy imported by build_robot: cold {cold['sympy_imported']}, "
          f"warm {warm['sympy_imported']}")

    # ------------------------------------------ 2. one evaluation at a state
    from closedchain.analysis import analyze_robot, nominal_state
    from closedchain.descriptor.compile import NativeFunction, compile_function
    from closedchain.model.robot import build_robot
    from closedchain.params import default_parameters
    from closedchain.simulation.simulate import build_closed_loop, robot_outputs, simulate

    params = default_parameters()
    model = build_robot(params)
    s = model.system
    rng = np.random.default_rng(1)
    x = nominal_state(params) + np.r_[rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.5, 0.5, 6)]
    pv = s.p_value
    print("\n2. one evaluation at a state (us per call, best of 5 x 5000)")
    print(f"   {'':8s}{'CasADi':>10s}{'native':>10s}{'bound':>10s}   shape")
    for name in ("M", "C", "G_F", "G_tau", "c", "J"):
        f = model.numeric[name]
        nat = compile_function(f)
        bound = nat.bind({1: pv})
        ref = np.array(f(x, pv))
        got = bound(x).reshape(ref.shape, order="F")
        assert np.allclose(got, ref, rtol=1e-14, atol=1e-14), name
        kind = "" if isinstance(nat, NativeFunction) else " (no C compiler: VM fallback)"
        print(f"   {name:8s}{per_call_us(lambda f=f: f(x, pv)):10.2f}"
              f"{per_call_us(lambda nat=nat: nat(x, pv)):10.2f}"
              f"{per_call_us(lambda b=bound: b(x)):10.2f}   {ref.shape}{kind}")
    allf = ca.Function("all", [s.x, s.p], [model.numeric[k](s.x, s.p)
                                           for k in ("M", "C", "G_F", "G_tau", "c", "J")])
    all_bound = compile_function(allf).bind({1: pv})
    print(f"   all six in one native function (bound): {per_call_us(lambda: all_bound(x)):.2f} us")

    # ------------------------------------------------ 3. coupling feedback
    _, _, fb = analyze_robot(params, model=model)
    u = np.array([0.2, -0.1, 0.05])
    uu = ca.SX.sym("u", s.n_inputs)
    forces = ca.Function("fb_forces", [s.x, uu, s.p, fb.alpha], [fb.r11 + ca.mtimes(fb.f1, uu)])
    forces_n = compile_function(forces).bind({2: pv, 3: fb.alpha_value})
    cl_free = build_closed_loop(params)
    assert np.allclose(forces_n(x, u), fb.joint_forces(x, u), rtol=1e-12, atol=1e-10)
    print("\n3. coupling feedback at the same state (us per call)")
    print(f"   joint forces F = r11 + f1 u, CasADi VM (fb.joint_forces):  "
          f"{per_call_us(lambda: fb.joint_forces(x, u)):8.2f}")
    print(f"   joint forces F = r11 + f1 u, native bound:                 "
          f"{per_call_us(lambda: forces_n(x, u)):8.2f}")
    print(f"   closed loop x' = a + B r + B f u, CasADi VM:               "
          f"{per_call_us(lambda: fb.vector_field(x, u)):8.2f}")
    print(f"   closed loop x' = a + B r + B f u, native bound (cl.rhs):   "
          f"{per_call_us(lambda: cl_free.rhs(x, u)):8.2f}")

    # --------------------------------------------------------------- 4. S1-S3
    print("\n4. scenarios, the default method and tolerances (CVODES, rtol 1e-12, atol 1e-14),"
          " best of 3")
    print(f"   {'':10s}{'wall (s)':>10s}{'nfev':>8s}{'us/eval':>9s}{'build (s)':>11s}"
          f"{'max|c| (m)':>12s}")
    cl_s3 = build_closed_loop(params, controller_outputs=robot_outputs(params))
    for name, cl in (("free", cl_free), ("torque", cl_free), ("paper", cl_s3)):
        first = simulate(name, params)  # builds its own closed loop: build time (warm cache)
        best = None
        for _ in range(3):
            r = simulate(name, params, closed_loop=cl)
            if best is None or r.stats["wall_time_s"] < best.stats["wall_time_s"]:
                best = r
        st = best.stats
        print(f"   {name:10s}{st['wall_time_s']:10.4f}{st['n_rhs_evaluations']:8d}"
              f"{st['us_per_rhs_evaluation']:9.2f}{first.stats['build_time_s']:11.3f}"
              f"{best.max_constraint_residual:12.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
