"""Work-precision diagrams: closedchain against independent peers (S1, S2, S3).

For each scenario a reference TCP trajectory (arm 1's tip at the 1 ms samples)
is closedchain's DOP853 run at rtol 1e-13, atol 1e-15.  For S1 and S2 it is
cross-checked against the Kane peer at the same tolerances; they must agree
to 1e-10 m, else the script exits with 1.  Then every side runs a sweep of
settings, and each setting gets

* its TCP error: the largest Euclidean distance ``|tcp - tcp_ref|`` over the
  samples;
* its wall time: the best of at least 5 repeats of the whole call as a user
  makes it, after one warm-up call (closedchain: ``cc.simulate(...)`` plus
  reading ``r.tcp``; the peers: their integration call plus the TCP at the
  samples; the S3 baseline: ``baseline.simulate_s3(...)`` plus the TCP).  Fast
  calls are repeated until 0.1 s is spent (at most 100 times), calls slower
  than :data:`SLOW_CALL_S` fewer times (the ``reps`` column): the same rule
  for every side.

Sides:

* closedchain: every method of ``closedchain.simulation.core.METHODS`` (read
  at run time) x rtol 1e-5 ... 1e-12, atol = rtol * 1e-2;
* Kane (``peers/kane.py``: sympy KanesMethod with dependent coordinates, scipy
  ``solve_ivp``): DOP853 and RK45 x the same tolerances;
* IDA (``peers/ida.py``: index-1 DAE, SUNDIALS IDA through scikit-sundae):
  the same tolerances;
* MuJoCo (``peers/mujoco_robot.py``: MJCF, ``connect`` constraints): RK4 x
  dt = 10, 5, 2, 1, 0.5, 0.25, 0.1 ms; Euler and implicitfast x 1, 0.5, 0.2,
  0.1 ms for comparison;
* S3 only: closedchain against the plain numpy baseline
  (``benchmarks/baseline.py``, DOP853 x the same tolerances).

It prints the table and, per scenario and target (S1 1e-9 m, S2 1e-6 m, S3
1e-7 m), each side's fastest setting that meets the target and the ratio
closedchain / fastest peer; it writes ``benchmarks/work_precision.png``
(error against time, log-log, one panel per scenario) and
``benchmarks/work_precision.md`` (the tables).  A peer whose package is
missing (mujoco, scikit-sundae) is skipped with a note.

Run from the repository root::

    PYTHONPATH=src .venv/bin/python benchmarks/work_precision.py [--quick] [--scenarios S1,S2]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from peers import ida as ida_peer  # noqa: E402
from peers import kane as kane_peer  # noqa: E402
from peers import mujoco_robot as mujoco_peer  # noqa: E402
from peers._common import SCENARIOS, max_error, start, tcp_of_q  # noqa: E402

TARGETS = {"S1": 1e-9, "S2": 1e-6, "S3": 1e-7}
REF_RTOL, REF_ATOL = 1e-13, 1e-15
#: Kane against closedchain at the reference tolerances (S1, S2)
AGREE_TOL = 1e-10
REPEATS = 5
#: a warm-up call slower than this gets fewer repeats (at least 2) so the run stays short
SLOW_CALL_S = 0.4
SLOW_BUDGET_S = 1.5
#: fast calls: repeated until this much time is spent (at most FAST_MAX_REPEATS times)
FAST_BUDGET_S = 0.1
FAST_MAX_REPEATS = 100
SIDES = ("closedchain", "Kane", "IDA", "MuJoCo", "baseline")
MARKERS = {"closedchain": "o", "Kane": "s", "IDA": "^", "MuJoCo": "D", "baseline": "v"}


@dataclass
class Row:
    scenario: str
    side: str
    method: str
    setting: str  # "rtol 1e-09" or "dt 1 ms"
    key: float  # rtol or dt, for sorting
    error: float
    time_s: float
    reps: int
    note: str = ""


def best_time(call: Callable[[], Any], repeats: int) -> tuple[Any, float, int]:
    """One warm-up call (its result is returned), then the best of ``repeats`` timed calls.

    Where the first timed call takes more than :data:`SLOW_CALL_S`, the repeats are cut
    to what fits :data:`SLOW_BUDGET_S` (at least 2).  Fast calls are repeated until
    :data:`FAST_BUDGET_S` is spent (at most :data:`FAST_MAX_REPEATS`), the same rule for
    every side: the best of a handful of millisecond calls on a shared machine is noise.
    The warm-up is not used for this: it may carry a one-off build.
    """
    out = call()
    best = math.inf
    done = 0
    spent = 0.0
    while done < repeats or (spent < FAST_BUDGET_S and done < FAST_MAX_REPEATS):
        t0 = time.perf_counter()
        call()
        dt = time.perf_counter() - t0
        spent += dt
        best = min(best, dt)
        done += 1
        if done == 1 and dt > SLOW_CALL_S:
            repeats = max(2, min(repeats, int(SLOW_BUDGET_S / dt)))
    return out, best, done


def measure(rows: list[Row], scenario: str, side: str, method: str, setting: str, key: float,
            call: Callable[[], tuple[np.ndarray, np.ndarray]], ref: np.ndarray,
            repeats: int) -> None:
    try:
        (t, tcp), wall, reps = best_time(call, repeats)
        if tcp.shape != ref.shape:
            raise RuntimeError(f"{tcp.shape[0]} samples, the reference has {ref.shape[0]}")
        err = max_error(tcp, ref)
        note = ""
    except Exception as exc:  # a setting that fails is a row, not the end of the run
        err, wall, reps, note = math.nan, math.nan, 0, f"failed: {str(exc)[:70]}"
    rows.append(Row(scenario, side, method, setting, key, err, wall, reps, note))
    err_s = f"{err:.2e}" if math.isfinite(err) else "-"
    time_s = f"{wall:.4f}" if math.isfinite(wall) else "-"
    print(f"  {side:11s} {method:12s} {setting:12s} err {err_s:>9s} m  {time_s:>8s} s  "
          f"x{reps} {note}", flush=True)


def tolerances(quick: bool) -> list[float]:
    return [1e-6, 1e-9, 1e-12] if quick else [10.0 ** -k for k in range(5, 13)]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run)")
    ap.add_argument("--scenarios", default="S1,S2,S3", help="comma-separated, of S1,S2,S3")
    ap.add_argument("--arms", type=int, default=3, help="default robot with this many arms")
    ap.add_argument("--params", default=None, help="a parameter file (TOML) instead")
    ap.add_argument("--repeats", type=int, default=REPEATS, help="timed repeats per setting")
    ap.add_argument("--out", default=str(HERE / "work_precision"),
                    help="prefix of the .png and .md written")
    args = ap.parse_args(argv)
    args.scenarios = [s.strip().upper() for s in args.scenarios.split(",") if s.strip()]
    bad = [s for s in args.scenarios if s not in SCENARIOS]
    if bad:
        ap.error(f"unknown scenario(s) {bad}: choose from S1, S2, S3")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t_start = time.perf_counter()
    import closedchain as cc
    from closedchain.params import default_parameters, load_parameters
    from closedchain.simulation.core import METHODS

    params = load_parameters(args.params) if args.params else default_parameters(args.arms)
    tols = tolerances(args.quick)
    notes: list[str] = []
    print(f"closedchain {cc.__version__}, methods {', '.join(METHODS)}; "
          f"{params.n_arms} arms; {os.cpu_count()} CPUs; "
          f"{'quick' if args.quick else 'full'} sweep, best of {args.repeats}")

    # ------------------------------------------------------------------ peers
    builds: list[str] = []
    t0 = time.perf_counter()
    kane = kane_peer.build(params)
    builds.append(f"Kane peer (KanesMethod + lambdify) {time.perf_counter() - t0:.2f} s")
    ida = None
    if ida_peer.AVAILABLE:
        t0 = time.perf_counter()
        ida = ida_peer.build(params)
        builds.append(f"IDA peer (Lagrange + lambdify) {time.perf_counter() - t0:.2f} s")
    else:
        notes.append("IDA peer skipped: scikit-sundae is not installed")
    mj = None
    if mujoco_peer.AVAILABLE:
        mj = mujoco_peer.build(params)
        builds.append(f"MuJoCo peer (MJCF compile) {mj.build_time_s * 1e3:.1f} ms")
    else:
        notes.append("MuJoCo peer skipped: mujoco is not installed")
    baseline_mod = None
    if "S3" in args.scenarios:
        if params.n_arms == 3:
            import baseline as baseline_mod  # benchmarks/baseline.py
        else:
            notes.append("S3 baseline skipped: it implements the 3-arm controller only")
    for n in notes:
        print("note:", n)
    print("builds (not timed):", "; ".join(builds))

    rows: list[Row] = []
    checks: list[str] = []
    done: list[str] = []  # the scenarios that ran
    failed = False
    for sc in args.scenarios:
        name = SCENARIOS[sc]
        print(f"\n== {sc} ({name}) ==")
        t0 = time.perf_counter()
        try:
            r_ref = cc.simulate(name, params, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL)
        except Exception as exc:  # e.g. S3 on a robot the built-in controller does not fit
            notes.append(f"{sc} skipped: closedchain's reference run failed: {exc}")
            print("note:", notes[-1])
            continue
        done.append(sc)
        t_ref, tcp_ref = np.asarray(r_ref.t), np.asarray(r_ref.tcp)
        msg = (f"{sc} reference: closedchain DOP853 rtol {REF_RTOL:g} atol {REF_ATOL:g}, "
               f"{t_ref.size} samples ({time.perf_counter() - t0:.2f} s, the first call in "
               "the process includes its build)")
        print(msg)
        builds.append(msg)
        st = start(params, sc) if sc != "S3" else None
        if st is not None:
            if st.t.shape != t_ref.shape or np.max(np.abs(st.t - t_ref)) > 1e-12:
                print("error: the peers' sample grid differs from closedchain's")
                return 1
            _, k_tcp, k_x, _ = kane_peer.simulate(kane, st, method="DOP853", rtol=REF_RTOL,
                                                  atol=REF_ATOL, full=True)
            d = max_error(k_tcp, tcp_ref)
            ok = d <= AGREE_TOL
            msg = (f"{sc}: max |tcp_closedchain - tcp_Kane| at rtol {REF_RTOL:g} = {d:.2e} m "
                   f"({'ok' if ok else 'FAILS'}, limit {AGREE_TOL:g})")
            print(msg)
            checks.append(msg)
            failed |= not ok
            if sc == "S1":
                msgs = energy_checks(r_ref, kane, k_x, ida, mj, st)
                for m in msgs:
                    print(m)
                checks += msgs
        if failed:
            print("error: the reference and the Kane peer disagree; no sweep")
            return 1

        rep = args.repeats
        for method in METHODS:
            for rt in tols:
                measure(rows, sc, "closedchain", method, f"rtol {rt:.0e}", rt,
                        _cc_call(cc, name, params, method, rt), tcp_ref, rep)
        if st is not None:
            for method in ("DOP853", "RK45"):
                for rt in tols:
                    measure(rows, sc, "Kane", method, f"rtol {rt:.0e}", rt,
                            lambda m=method, r=rt: kane_peer.simulate(
                                kane, st, method=m, rtol=r, atol=r * 1e-2), tcp_ref, rep)
            if ida is not None:
                for rt in tols:
                    measure(rows, sc, "IDA", "IDA (BDF)", f"rtol {rt:.0e}", rt,
                            lambda r=rt: ida_peer.simulate(ida, st, rtol=r, atol=r * 1e-2),
                            tcp_ref, rep)
            if mj is not None:
                for integ, dts in mujoco_settings(args.quick):
                    for dt in dts:
                        measure(rows, sc, "MuJoCo", integ, f"dt {dt * 1e3:g} ms", dt,
                                lambda i=integ, h=dt: mujoco_peer.simulate(
                                    mj, st, dt=h, integrator=i), tcp_ref, rep)
        elif baseline_mod is not None:
            t0 = time.perf_counter()
            bm = baseline_mod.build_baseline(params)
            builds.append(f"S3 baseline (sympy subs + lambdify) {time.perf_counter() - t0:.2f} s")
            print(builds[-1])
            for rt in tols:
                measure(rows, sc, "baseline", "DOP853", f"rtol {rt:.0e}", rt,
                        _baseline_call(baseline_mod, bm, params, rt), tcp_ref, rep)
    total = time.perf_counter() - t_start

    table = format_table(rows)
    args.scenarios = done
    if not done:
        print("error: no scenario ran")
        return 1
    summary = format_summary(rows, done)
    print("\n" + table + "\n\n" + summary)
    print(f"\ntotal run time {total:.1f} s")
    write_outputs(args, rows, table, summary, checks + builds, notes, total, METHODS,
                  cc.__version__)
    return 0


def _cc_call(cc: Any, name: str, params: Any, method: str, rt: float) -> Callable[[], Any]:
    def call() -> tuple[np.ndarray, np.ndarray]:
        r = cc.simulate(name, params, method=method, rtol=rt, atol=rt * 1e-2)
        return r.t, np.asarray(r.tcp)

    return call


def _baseline_call(mod: Any, bm: Any, params: Any, rt: float) -> Callable[[], Any]:
    def call() -> tuple[np.ndarray, np.ndarray]:
        res = mod.simulate_s3(bm, rtol=rt, atol=rt * 1e-2)
        return res["t"], tcp_of_q(params, res["x"][:, : 2 * params.n_arms])

    return call


def mujoco_settings(quick: bool) -> list[tuple[str, list[float]]]:
    if quick:
        return [("RK4", [1e-2, 2e-3, 1e-3, 5e-4])]
    return [("RK4", [1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1e-4]),
            ("Euler", [1e-3, 5e-4, 2e-4, 1e-4]),
            ("implicitfast", [1e-3, 5e-4, 2e-4, 1e-4])]


def energy_checks(r_ref: Any, kane: Any, k_x: np.ndarray, ida: Any, mj: Any,
                  st: Any) -> list[str]:
    """S1: (max T - min T) / T(0) of each side at a tight setting."""
    out = []
    drift = getattr(r_ref, "energy_drift_rel", None)
    if drift is not None:
        out.append(f"S1 energy drift (max-min)/T0: closedchain DOP853 rtol {REF_RTOL:g}: "
                   f"{drift:.2e}")
    T = kane.kinetic_energy(k_x)
    out.append(f"S1 energy drift (max-min)/T0: Kane DOP853 rtol {REF_RTOL:g}: "
               f"{(T.max() - T.min()) / T[0]:.2e}")
    if ida is not None:
        _, _, y, _ = ida_peer.simulate(ida, st, rtol=1e-12, atol=1e-14, full=True)
        T = ida.kinetic_energy(y)
        out.append(f"S1 energy drift (max-min)/T0: IDA rtol 1e-12: "
                   f"{(T.max() - T.min()) / T[0]:.2e}")
    if mj is not None:
        for dt in (1e-3, 1e-4):
            _, _, qp, qv = mujoco_peer.simulate(mj, st, dt=dt, full=True)
            T = mj.kinetic_energy(qp, qv)
            out.append(f"S1 energy drift (max-min)/T0: MuJoCo RK4 dt {dt * 1e3:g} ms: "
                       f"{(T.max() - T.min()) / T[0]:.2e}")
    return out


# ---------------------------------------------------------------------- output


def format_table(rows: list[Row]) -> str:
    lines = ["| scenario | side | method | setting | TCP error [m] | time [s] | reps | note |",
             "|---|---|---|---|---:|---:|---:|---|"]
    for r in rows:
        err = f"{r.error:.2e}" if math.isfinite(r.error) else "-"
        tm = f"{r.time_s:.4f}" if math.isfinite(r.time_s) else "-"
        lines.append(f"| {r.scenario} | {r.side} | {r.method} | {r.setting} | {err} | {tm} | "
                     f"{r.reps} | {r.note} |")
    return "\n".join(lines)


def fastest(rows: list[Row], scenario: str, side: str, target: float) -> Row | None:
    ok = [r for r in rows if r.scenario == scenario and r.side == side
          and math.isfinite(r.error) and r.error <= target and math.isfinite(r.time_s)]
    return min(ok, key=lambda r: r.time_s) if ok else None


def format_summary(rows: list[Row], scenarios: list[str]) -> str:
    lines = []
    for sc in scenarios:
        target = TARGETS[sc]
        lines.append(f"{sc}: fastest setting with TCP error <= {target:g} m")
        lines.append("")
        lines.append("| side | method | setting | TCP error [m] | time [s] | closedchain / side |")
        lines.append("|---|---|---|---:|---:|---:|")
        best = {side: fastest(rows, sc, side, target) for side in SIDES
                if any(r.scenario == sc and r.side == side for r in rows)}
        ours = best.get("closedchain")
        for side, r in best.items():
            if r is None:
                closest = min((x for x in rows if x.scenario == sc and x.side == side
                               and math.isfinite(x.error)), key=lambda x: x.error, default=None)
                extra = (f" (smallest error {closest.error:.1e} m, {closest.method} "
                         f"{closest.setting})" if closest else "")
                lines.append(f"| {side} | none meets the target{extra} | | | | |")
                continue
            ratio = f"{ours.time_s / r.time_s:.2f}" if ours else "-"
            lines.append(f"| {side} | {r.method} | {r.setting} | {r.error:.2e} | "
                         f"{r.time_s:.4f} | {ratio} |")
        peers = [r for s, r in best.items() if s != "closedchain" and r is not None]
        if ours and peers:
            fp = min(peers, key=lambda r: r.time_s)
            lines.append("")
            lines.append(f"{sc}: closedchain / fastest peer ({fp.side} {fp.method} "
                         f"{fp.setting}) = {ours.time_s:.4f} / {fp.time_s:.4f} s = "
                         f"**{ours.time_s / fp.time_s:.2f}**")
        elif not ours:
            lines.append("")
            lines.append(f"{sc}: closedchain meets no setting of the target")
        lines.append("")
    return "\n".join(lines).rstrip()


def write_outputs(args: argparse.Namespace, rows: list[Row], table: str, summary: str,
                  checks: list[str], notes: list[str], total: float, methods: tuple[str, ...],
                  version: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scs = args.scenarios
    fig, axes = plt.subplots(1, len(scs), figsize=(5.4 * len(scs), 4.8), squeeze=False)
    keys = list(dict.fromkeys((r.side, r.method) for r in rows))
    cmap = plt.get_cmap("tab20")
    # the ten dark tab20 colours first, then the light ones
    colour = {k: cmap((2 * i) % 20 + (2 * i // 20) % 2) for i, k in enumerate(keys)}
    handles: dict[str, Any] = {}
    for ax, sc in zip(axes[0], scs, strict=True):
        series: dict[tuple[str, str], list[Row]] = {}
        for r in rows:
            if r.scenario == sc and math.isfinite(r.error) and math.isfinite(r.time_s):
                series.setdefault((r.side, r.method), []).append(r)
        for (side, method), rs in series.items():
            rs = sorted(rs, key=lambda r: -r.key)  # along the sweep: loose to tight
            (line,) = ax.loglog([r.time_s for r in rs], [max(r.error, 1e-16) for r in rs],
                                marker=MARKERS.get(side, "x"), ms=4, lw=1,
                                ls="-" if side == "closedchain" else "--",
                                color=colour[(side, method)])
            handles.setdefault(f"{side} {method}", line)
        ax.axhline(TARGETS[sc], color="k", lw=0.8, ls=":")
        ax.set_title(f"{sc} ({SCENARIOS[sc]}), target {TARGETS[sc]:g} m")
        ax.set_xlabel("wall time of the whole call [s]")
        ax.set_ylabel("max TCP error [m]")
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(list(handles.values()), list(handles), loc="lower center", fontsize=7,
               ncol=min(7, len(handles)), frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    png = Path(args.out + ".png")
    fig.savefig(png, dpi=120)
    plt.close(fig)

    import matplotlib as mpl
    import numpy
    import scipy
    import sympy

    versions = [f"closedchain {version}", f"numpy {numpy.__version__}",
                f"scipy {scipy.__version__}", f"sympy {sympy.__version__}",
                f"matplotlib {mpl.__version__}"]
    if mujoco_peer.AVAILABLE:
        versions.append(f"mujoco {mujoco_peer.mujoco.__version__}")
    if ida_peer.AVAILABLE:
        import sksundae

        versions.append(f"scikit-sundae {getattr(sksundae, '__version__', '?')}")
    md = [
        "# Work-precision: closedchain against independent peers",
        "",
        f"Written by `benchmarks/work_precision.py{' --quick' if args.quick else ''}` "
        f"(scenarios {', '.join(scs)}; {time.strftime('%Y-%m-%d %H:%M')}; total "
        f"{total:.0f} s).",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}; {', '.join(versions)}.",
        f"closedchain methods: {', '.join(methods)}.",
        "",
        f"Reference: closedchain DOP853 at rtol {REF_RTOL:g}, atol {REF_ATOL:g}. Error: max "
        "over the 1 ms samples of the Euclidean TCP distance to it. Time: best of at least "
        f"{args.repeats} repeats of the whole call after one warm-up (repeated until "
        f"{FAST_BUDGET_S:g} s is spent, at most {FAST_MAX_REPEATS}; fewer, at least 2, "
        f"where one call takes more than {SLOW_CALL_S:g} s: the `reps` column), the same "
        "rule for every side; the machine may be shared, so times carry noise. closedchain "
        "and Kane/IDA/baseline: atol = rtol * 1e-2. MuJoCo: solref (3 dt, 1), solimp "
        "0.9999; dt above 1 ms is interpolated (cubic Hermite) to the 1 ms samples.",
        "",
        "## Checks",
        "",
        *[f"- {c}" for c in checks],
        *[f"- note: {n}" for n in notes],
        "",
        "## Fastest setting per side meeting the target",
        "",
        summary,
        "",
        "## All settings",
        "",
        table,
        "",
        f"![work-precision]({png.name})",
        "",
    ]
    Path(args.out + ".md").write_text("\n".join(md))
    print(f"wrote {png} and {args.out}.md")


if __name__ == "__main__":
    sys.exit(main())
