"""The command line for any mechanism: ``--example NAME`` and ``--model FILE.py:FUNCTION``.

``closedchain simulate --example four_bar --out DIR`` runs a gallery module's
default run; ``--model my.py:build`` calls ``build()`` from the user's file,
which returns a :class:`~closedchain.mechanics.Mechanism` -- simulated from
its default state, or from the consistent state nearest the zero state, for
``--duration`` seconds -- or a dict with ``"mechanism"`` and any keywords of
:func:`closedchain.simulate` (``duration``, ``q``, ``u``, ``inputs``,
``controller``, ``coupling_poles``, ``breakpoints``).  Both write
``trajectory.csv``, ``summary.json`` and the figures.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from closedchain.errors import ModelError, ScenarioError, SimulationError

#: what a --model function may return besides the mechanism
RUN_KEYS = ("duration", "q", "u", "inputs", "controller", "coupling_poles", "breakpoints")
DEFAULT_DURATION = 1.0


def load_model(spec: str) -> tuple[Any, dict[str, Any]]:
    """``(mechanism, simulate keywords)`` from ``FILE.py:FUNCTION``."""
    from closedchain.mechanics.mechanism import Mechanism

    path_text, sep, func_name = spec.rpartition(":")
    if not sep or not path_text or not func_name:
        raise ModelError(f"--model {spec!r}: write FILE.py:FUNCTION (e.g. my_linkage.py:build)")
    path = Path(path_text)
    if not path.is_file():
        raise ModelError(f"--model {spec!r}: no such file {path}")
    name = f"closedchain_user_model_{abs(hash(str(path.resolve())))}"
    module_spec = importlib.util.spec_from_file_location(name, path)
    if module_spec is None or module_spec.loader is None:
        raise ModelError(f"--model {spec!r}: {path} is not a Python file")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - the user's code: report what it raised, where
        raise ModelError(f"--model {spec!r}: importing {path} raised {type(exc).__name__}: "
                         f"{exc}") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        known = sorted(k for k, v in vars(module).items() if callable(v) and not k.startswith("_")
                       and getattr(v, "__module__", None) == name)
        raise ModelError(f"--model {spec!r}: {path} has no function {func_name!r}"
                         + (f" (functions there: {', '.join(known)})" if known else ""))
    try:
        result = func()
    except ModelError:
        raise
    except Exception as exc:  # noqa: BLE001 - the user's code
        raise ModelError(f"--model {spec!r}: {func_name}() raised {type(exc).__name__}: "
                         f"{exc}") from None
    if isinstance(result, Mechanism):
        return result, {}
    if isinstance(result, Mapping) and isinstance(result.get("mechanism"), Mechanism):
        extra = sorted(set(result) - {"mechanism", *RUN_KEYS})
        if extra:
            raise ModelError(f"--model {spec!r}: {func_name}() returned unknown keys {extra} "
                             f"(allowed: mechanism, {', '.join(RUN_KEYS)})")
        return result["mechanism"], {k: v for k, v in result.items() if k != "mechanism"}
    raise ModelError(f"--model {spec!r}: {func_name}() returned {type(result).__name__}; it "
                     "must return a closedchain.Mechanism (Mechanism.from_system(...)) or a dict "
                     "with 'mechanism' and simulate() keywords")


def _start(mech: Any, kw: dict[str, Any]) -> dict[str, Any]:
    """Fill in a start state where the model gave none."""
    from closedchain.mechanics.consistent import consistent_state

    if kw.get("q") is not None:
        return kw
    if mech.default_state is not None:
        q, u = mech.split(mech.default_state)
    else:
        try:
            q, u = consistent_state(mech, q=None, u=kw.get("u"))
        except ModelError as exc:
            raise ModelError(f"{exc}; return {{'mechanism': mech, 'q': [...]}} from the model "
                             "function to give the start") from None
    return {**kw, "q": q, "u": u}


def simulate_mechanism_command(args: argparse.Namespace) -> int:
    """``closedchain simulate --example NAME`` / ``--model FILE.py:FUNCTION``."""
    from closedchain.simulation.core import simulate_mechanism

    if args.params:
        raise ScenarioError("--params is the robot's parameter file; it does not apply to "
                            "--example / --model")
    from closedchain.cache import out_folder

    out = out_folder(args.out)
    solver = {"method": args.method, "rtol": args.rtol, "atol": args.atol, "dt": args.dt}
    progress = not args.no_progress and sys.stderr.isatty()
    try:
        if args.example:
            from closedchain.examples import load_example

            module = load_example(args.example)
            extra = {"duration": args.duration} if args.duration is not None else {}
            traj = module.run(**solver, **extra)
        else:
            mech, kw = load_model(args.model)
            kw = _start(mech, kw)
            if args.duration is not None:
                kw["duration"] = args.duration
            kw.setdefault("duration", DEFAULT_DURATION)
            traj = simulate_mechanism(mech, kw.pop("duration"), kw.pop("q"), kw.pop("u", None),
                                      progress=progress, **kw, **solver)
    except SimulationError as exc:
        if exc.partial is not None:
            _write(exc.partial, out, getattr(args, "file_format", "csv"))
            t_end = exc.partial.t[-1] if exc.partial.t.size else 0.0
            exc.args = (f"{exc} -- partial results up to t = {t_end:.6g} s written to "
                        f"{out}/",)
            exc.partial = None
        raise
    paths = _write(traj, out, getattr(args, "file_format", "csv"))
    s = traj.summary()
    resid = s["max_constraint_residual"]
    print(f"{traj.mechanism.name}: {s['n_samples']} samples to t = {s['t_end']:.4g} s, "
          f"integration {s['wall_time_s']:.3f} s, {s['n_rhs_evaluations']} rhs evaluations, "
          f"build {s['build_time_s']:.2f} s")
    print(f"  integrator: {s['settings'].get('integrator', s['solver']['method'])}")
    for note in s["settings"].get("notes") or ():
        print(f"  note: {note}")
    line = f"  max |c| {resid:.3g}" if resid is not None else "  "
    if s["energy_drift_rel"] is not None:
        line += f", energy drift {s['energy_drift_rel']:.3g}"
    if s["max_tracking_error"] is not None:
        line += f", max tracking error {s['max_tracking_error']:.3g}"
    print(line)
    for p in paths:
        print(f"  wrote {p}")
    return 0


def _write(traj: Any, out: Path, fmt: str = "csv") -> list[Path]:
    try:
        paths = list(traj.save(out, fmt).values())
        paths += list(traj.plot(out).values())
    except OSError as exc:
        raise ScenarioError(f"--out {out}: cannot write the results there "
                            f"({exc.strerror or exc})") from None
    return paths


def analyze_mechanism_command(args: argparse.Namespace) -> Any:
    """The report of ``closedchain analyze --example NAME`` / ``--model FILE.py:FUNCTION``."""
    from closedchain.analysis import analyze

    if args.params:
        raise ScenarioError("--params is the robot's parameter file; it does not apply to "
                            "--example / --model")
    if args.example:
        from closedchain.examples import load_example

        module = load_example(args.example)
        mech = module.mechanism()
        q, u = module.start(mech)
    else:
        mech, kw = load_model(args.model)
        kw = _start(mech, kw)
        q, u = kw["q"], kw.get("u")
    return analyze(mech, q, u)
