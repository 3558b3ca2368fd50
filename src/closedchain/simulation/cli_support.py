"""The ``simulate`` and ``reproduce`` commands (robot.md output contract)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from closedchain.cache import out_folder
from closedchain.errors import ScenarioError, SimulationError


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number")
    return v


def add_commands(add: Any) -> None:
    from closedchain.simulation.settings import (
        COMPILED_ATOL,
        COMPILED_RTOL,
        DEFAULT_ATOL,
        DEFAULT_DT,
        DEFAULT_METHOD,
        DEFAULT_RTOL,
        METHODS,
    )

    def integrator_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                       help=f"integrator (default {DEFAULT_METHOD}: SUNDIALS CVODES on the "
                       "compiled closed loop; CVODES-BDF for stiff runs; the others are "
                       "scipy's solve_ivp)")
        p.add_argument("--rtol", type=_positive_float, default=None,
                       help=f"relative tolerance (default {COMPILED_RTOL:g} for CVODES, "
                       f"{DEFAULT_RTOL:g} for solve_ivp's methods)")
        p.add_argument("--atol", type=_positive_float, default=None,
                       help=f"absolute tolerance (default {COMPILED_ATOL:g} for CVODES, "
                       f"{DEFAULT_ATOL:g} for solve_ivp's methods)")
        p.add_argument("--dt", type=_positive_float, default=DEFAULT_DT,
                       help=f"output sample period in s (default {DEFAULT_DT:g})")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.add_argument("--format", choices=("csv", "npz"), default="csv", dest="file_format",
                       help="trajectory file: csv (default) or npz (binary, for big runs)")

    p = add("simulate", "simulate a scenario of the robot (free, torque, paper or a .toml file), "
            "a gallery example (--example) or your own mechanism (--model), and write "
            "trajectory.csv and summary.json")
    p.add_argument("scenario", metavar="SCENARIO", nargs="?",
                   help="built-in name (free = S1, torque = S2, paper = S3) or a scenario file")
    p.add_argument("--example", metavar="NAME",
                   help="a gallery mechanism instead of the robot (see closedchain examples)")
    p.add_argument("--model", metavar="FILE.py:FUNCTION",
                   help="your own mechanism: FUNCTION() returns a closedchain.Mechanism, or a dict "
                   "with 'mechanism' and simulate() keywords (duration, q, u, inputs, controller)")
    p.add_argument("--duration", metavar="S", type=_positive_float,
                   help="run length in s for --example / --model (default: the example's, or "
                   "1 s)")
    p.add_argument("--out", metavar="DIR", default="out", help="output folder (default out)")
    p.add_argument("--plot", action="store_true",
                   help="also write the figures as PNG (always for --example / --model)")
    integrator_options(p)
    p.set_defaults(func=cmd_simulate)

    p = add("workspace", "the workspace atlas: where the TCP can go, the conditioning of the "
            "coupling and decoupling matrices and the torque per newton of TCP force; writes "
            "workspace.csv and heat maps")
    p.add_argument("--resolution", metavar="M", type=int, default=None,
                   help="grid points per axis (default 45: 2025 points)")
    p.add_argument("--out", metavar="DIR", default="out/workspace",
                   help="output folder (default out/workspace)")
    p.set_defaults(func=cmd_workspace)

    p = add("sweep", "run a study over parameter and scenario values (a sweep file) on Dask, "
            "locally or on a cluster; writes runs.csv")
    p.add_argument("sweep_file", metavar="SWEEP.toml")
    p.add_argument("--out", metavar="DIR", default="out/sweep",
                   help="output folder (default out/sweep); a rerun skips the runs done")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://HOST:PORT); default: a local cluster")
    p.add_argument("--workers", metavar="N", type=int, default=None,
                   help="local worker processes (default: the core count)")
    p.add_argument("--keep-trajectories", action="store_true",
                   help="also write each run's trajectory to runs/<run>/")
    p.add_argument("--dry-run", action="store_true",
                   help="print the runs the sweep would do (and those done), run nothing")
    integrator_options(p)
    p.set_defaults(func=cmd_sweep)

    p = add("scenario", "print a scenario (built-in name or file) in the scenario-file layout")
    p.add_argument("action", choices=("show",), help="show: print it as TOML")
    p.add_argument("name", metavar="NAME", help="free, torque, paper or a scenario file")
    p.set_defaults(func=cmd_scenario)

    p = add("examples", "list the gallery of mechanisms (closedchain simulate --example NAME)")
    p.set_defaults(func=cmd_examples)

    p = add("reproduce", "run S3 (the paper's section 4) and write the paper's figures 3-5, "
            "torques, tracking error and an animation")
    p.add_argument("--out", metavar="DIR", default="out/paper",
                   help="output folder (default out/paper)")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF")
    integrator_options(p)
    p.set_defaults(func=cmd_reproduce)


def _run(args: argparse.Namespace, scenario: str):
    from closedchain.cli import _params
    from closedchain.simulation.simulate import simulate

    params = _params(args.params)
    progress = not args.no_progress and sys.stderr.isatty()
    out = out_folder(args.out)
    try:
        return simulate(scenario, params, method=args.method, rtol=args.rtol, atol=args.atol,
                        dt=args.dt, progress=progress, _cli=True), out
    except SimulationError as exc:
        if exc.partial is not None:
            _save(exc.partial, out, getattr(args, "file_format", "csv"))
            t_end = exc.partial.t[-1] if exc.partial.t.size else 0.0
            exc.args = (f"{exc} -- partial results up to t = {t_end:.6g} s written to "
                        f"{out}/",)
            exc.partial = None
        raise


def _report(result, paths) -> None:
    s = result.summary()
    resid = s["max_constraint_residual"]
    drift = s["energy_drift_rel"]
    print(f"{result.scenario.name}: {s['n_samples']} samples to t = {s['t_end']:.4g} s, "
          f"integration {s['wall_time_s']:.3f} s, {s['n_rhs_evaluations']} rhs evaluations, "
          f"build {s['build_time_s']:.2f} s")
    print(f"  integrator: {s['settings'].get('integrator', s['solver']['method'])}")
    for note in s["settings"].get("notes") or ():
        print(f"  note: {note}")
    extra = f"max |c| {resid:.3g} m" if resid is not None else ""
    if drift is not None:
        extra += f", energy drift {drift:.3g}"
    if s["max_tracking_error"] is not None:
        extra += f", max TCP error {s['max_tracking_error']:.3g} m"
    print("  " + extra)
    for p in paths:
        print(f"  wrote {p}")


def _save(result, out: Path, fmt: str = "csv") -> list[Path]:
    try:
        return list(result.save(out, fmt).values())
    except OSError as exc:
        raise ScenarioError(f"--out {out}: cannot write the results there "
                            f"({exc.strerror or exc})") from None


def cmd_simulate(args: argparse.Namespace) -> int:
    chosen = [k for k in ("scenario", "example", "model") if getattr(args, k)]
    if len(chosen) != 1:
        raise ScenarioError("simulate: give one of SCENARIO, --example NAME or --model "
                            "FILE.py:FUNCTION" + (f" (got {', '.join(chosen)})" if chosen else ""))
    if args.scenario is None:
        from closedchain.mechanics.cli_support import simulate_mechanism_command

        return simulate_mechanism_command(args)
    if args.duration is not None:
        raise ScenarioError("--duration applies to --example / --model; a scenario sets its "
                            "duration in its file")
    result, out = _run(args, args.scenario)
    paths = _save(result, out, args.file_format)
    if args.plot:
        paths += list(result.plot(out).values())
    _report(result, paths)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    result, out = _run(args, "paper")
    paths = _save(result, out, args.file_format)
    paths += list(result.plot(out).values())
    if not args.no_animation:
        from closedchain.animation import animate

        paths.append(animate(result, out / "robot.gif"))
    _report(result, paths)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from closedchain.study import InterruptedSweep, load_sweep, run_sweep
    from closedchain.study.execute import describe

    out_folder(args.out)
    sweep = load_sweep(args.sweep_file, args.params)
    if args.dry_run:
        print(describe(sweep, Path(args.out), method=args.method, rtol=args.rtol,
                       atol=args.atol, dt=args.dt))
        return 0
    try:
        result = run_sweep(sweep, Path(args.out),
                           scheduler=args.scheduler, workers=args.workers,
                           method=args.method, rtol=args.rtol, atol=args.atol, dt=args.dt,
                           keep_trajectories=args.keep_trajectories,
                           file_format=args.file_format,
                           progress=not args.no_progress and sys.stderr.isatty())
    except InterruptedSweep as exc:
        from closedchain.cli import EXIT_SIGNAL

        print(f"closedchain: {exc}", file=sys.stderr)
        return EXIT_SIGNAL.get(exc.signal, 130)
    print(result.summary_line())
    from closedchain.cli import EXIT_SIMULATION

    return 0 if not result.failed else EXIT_SIMULATION


def cmd_scenario(args: argparse.Namespace) -> int:
    from closedchain.simulation.scenario import dumps_scenario, get_scenario

    if args.params:
        raise ScenarioError("scenario show: --params is for the robot, not the scenario")
    sys.stdout.write(dumps_scenario(get_scenario(args.name)))
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    from closedchain.cli import _params
    from closedchain.workspace import workspace_atlas

    if args.resolution is not None and not 2 <= args.resolution <= 2000:
        raise ScenarioError(f"--resolution {args.resolution}: give 2 ... 2000 points per axis")
    out_folder(args.out)
    atlas = workspace_atlas(_params(args.params), args.resolution)
    try:
        paths = atlas.save(Path(args.out))
    except OSError as exc:
        raise ScenarioError(f"--out {args.out}: cannot write the results there "
                            f"({exc.strerror or exc})") from None
    n = atlas.x.size
    print(f"workspace: {n} grid points, {int(atlas.reachable.sum())} reachable, "
          f"{atlas.time_s:.2f} s")
    for note in atlas.notes:
        print(f"  note: {note}")
    for p in paths.values():
        print(f"  wrote {p}")
    return 0


def cmd_examples(args: argparse.Namespace) -> int:
    from closedchain.examples import GALLERY

    if args.params:
        raise ScenarioError("examples: --params is for the robot")
    width = max(len(n) for n in GALLERY)
    for name, (_, text) in GALLERY.items():
        print(f"{name:<{width}}  {text}")
    print("\nrun one:  closedchain simulate --example NAME --out DIR")
    return 0
