"""Command-line interface: ``closedchain model|analyze|simulate|reproduce``.

A thin layer over the library.  Every error the user can cause is printed as
one line (``closedchain: error: ...``) with a non-zero exit status, never a
traceback; set ``CLOSEDCHAIN_DEBUG=1`` to see tracebacks of internal errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from closedchain import __version__
from closedchain.errors import ClosedChainError, SimulationError

EXIT_USER_ERROR = 2
#: a run that had to stop (near-singular configuration, integrator failure, numerical
#: overflow): the input was valid, the computation could not go on
EXIT_SIMULATION = 3
EXIT_INTERNAL = 4
#: the options that take a number (a value such as ``-1e-9`` must not read as an option)
_NUMBER_OPTIONS = ("--rtol", "--atol", "--dt", "--duration")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, no traceback
        self.print_usage(sys.stderr)
        self.exit(EXIT_USER_ERROR, f"closedchain: error: {message}\n")


def _params(path: str | None):
    from closedchain.params import default_parameters, load_parameters

    return load_parameters(path) if path else default_parameters()


# ------------------------------------------------------------------ model
def _matrix_strings(m) -> list[list[str]]:
    return [[str(m[i, j]) for j in range(m.shape[1])] for i in range(m.shape[0])]


def cmd_model(args: argparse.Namespace) -> int:
    import sympy as sp

    from closedchain.model.robot import build_robot

    params = _params(args.params)
    model = build_robot(params)
    sym = model.symbolic()
    arm = sym["arm"]
    s = model.system
    dims = {
        "n_arms": params.n_arms,
        "coordinates": model.n_coordinates,
        "fictitious_inputs": s.n_fictitious,
        "inputs": s.n_inputs,
        "constraints": s.n_constraints,
        "state": s.state_dim,
    }
    names = {
        "coordinates": list(s.state_names[: model.n_coordinates]),
        "fictitious_inputs": list(s.fictitious_names),
        "inputs": list(s.input_names),
        "constraints": list(s.output_names),
    }
    pieces = {"M_i": arm.M, "C_i": arm.C, "G_iF": arm.G_F, "G_itau": arm.G_tau,
              "r_ie": arm.tip}
    cons = sym["constraints"]
    if args.format == "json":
        out = {
            "version": __version__,
            "arm": {
                "equation": "M_i(q_i) ddq_i + C_i(dq_i, q_i) = G_iF(q_i) F_i + G_itau(q_i) tau_i",
                "coordinates": [str(v) for v in arm.q],
                "parameters": [str(v) for v in arm.params],
                **{k: _matrix_strings(v) for k, v in pieces.items()},
                "kinetic_energy": str(arm.energy),
            },
            "dimensions": dims,
            "names": names,
            "constraints": [str(e) for e in cons],
            "parameters": json.loads(json.dumps(_params_dict(params))),
        }
        print(json.dumps(out, indent=2))
    elif args.format == "latex":
        arm_names = _latex_names(arm.M.free_symbols | arm.C.free_symbols | arm.tip.free_symbols)
        con_names = _latex_names(cons.free_symbols)
        heads = {"M_i": "M_i", "C_i": "C_i", "G_iF": "G_{iF}", "G_itau": "G_{i\\tau}",
                 "r_ie": "r_{ie}"}
        print("% one arm (paper eq. 8): M_i \\ddot q_i + C_i = G_{iF} F_i + G_{i\\tau} \\tau_i")
        for k, v in pieces.items():
            print(f"{heads[k]} = {sp.latex(v, symbol_names=arm_names)}")
        print(f"% dimensions: {dims}")
        print("% constraints (paper eq. 10): 0 = c(q)")
        for name, e in zip(names["constraints"], cons, strict=True):
            print(f"c_{{{name[1:]}}} = {sp.latex(e, symbol_names=con_names)}")
    else:
        print(f"closedchain {__version__}: {params.n_arms}-arm planar parallel robot")
        print("one arm (paper eq. 8): M_i(q_i) q_i'' + C_i = G_iF(q_i) F_i + G_itau(q_i) tau_i")
        print(f"  q_i = {list(map(str, arm.q))}, parameters {list(map(str, arm.params))}")
        for k, v in pieces.items():
            print(f"{k} =")
            print("  " + sp.pretty(v, use_unicode=False).replace("\n", "\n  "))
        print("assembled (eqs. 9-14): " + ", ".join(f"{k} {v}" for k, v in dims.items()))
        print("constraints (eq. 10), 0 = ")
        for name, e in zip(names["constraints"], cons, strict=True):
            print(f"  {name} = {e}")
    return 0


_LATEX_ARM = {"Th1": r"\Theta_{i1}", "Th2": r"\Theta_{i2}", "l1": "l_{i1}", "l2": "l_{i2}",
              "m1": "m_{i1}", "m2": "m_{i2}", "me": "m_{ie}", "r0x": "r_{i0x}",
              "r0y": "r_{i0y}", "q1": "q_{i1}", "q2": "q_{i2}", "dq1": r"\dot q_{i1}",
              "dq2": r"\dot q_{i2}"}


def _latex_names(symbols) -> dict:
    """Paper notation for the arm's symbols (``l1`` -> ``l_{i1}``, ``l1_3`` -> ``l_{31}``)."""
    out = {}
    for sym in symbols:
        name = str(sym)
        base, _, arm = name.partition("_")
        if base in _LATEX_ARM:
            tex = _LATEX_ARM[base]
            out[sym] = tex.replace("i", arm, 1) if arm else tex
        elif base.startswith("q") and len(base) == 3:
            out[sym] = f"q_{{{base[1:]}}}"
    return out


def _params_dict(params) -> dict:
    from closedchain.params import parameters_to_dict

    return parameters_to_dict(params)


# ------------------------------------------------------------------ analyze
def cmd_analyze(args: argparse.Namespace) -> int:
    from closedchain.analysis import analyze_robot
    from closedchain.errors import RankConditionError

    if args.example and args.model:
        raise ClosedChainError("analyze: give --example or --model, not both")
    if args.example or args.model:
        return _analyze_mechanism(args)
    params = _params(args.params)
    try:
        _, cda, fb = analyze_robot(params)
    except RankConditionError as exc:
        if args.format == "json":  # the report still says what failed, where
            point = None if exc.point is None else [float(v) for v in exc.point]
            print(json.dumps({"regular": False, "version": __version__, "error": {
                "message": str(exc), "step": exc.step, "what": exc.what, "rank": exc.rank,
                "expected": exc.expected, "point": point}}, indent=2))
        raise
    if args.format == "json":
        report = cda.report()
        report["coupling_poles"] = [list(p) for p in fb.poles]
        report["version"] = __version__
        print(json.dumps(report, indent=2))
    else:
        print(cda.text())
        print(f"  coupling feedback: poles {list(fb.poles[0])} on each of "
              f"{len(fb.chains)} constraint chains; joint forces x2 = r11 + f1 u")
    return 0


def _analyze_mechanism(args: argparse.Namespace) -> int:
    from closedchain.errors import RankConditionError
    from closedchain.mechanics.cli_support import analyze_mechanism_command

    rep = analyze_mechanism_command(args)
    if args.format == "json":
        print(json.dumps(rep.to_dict(), indent=2))
    else:
        print(rep.text())
    if not rep.regular:  # the report says where; the exit status says it failed
        first = rep.cda.irregularities[0].message if rep.cda is not None else str(rep.error)
        raise RankConditionError(f"not a regular point of the constraint dynamics algorithm: "
                                 f"{first}")
    return 0


# ------------------------------------------------------------------ parser
EPILOG = {
    "model": "example:\n  closedchain model --format json\n  closedchain model --params robot.toml",
    "analyze": "example:\n  closedchain analyze --format json --params robot.toml",
    "simulate": "examples:\n  closedchain simulate paper --out out/s3\n"
    "  closedchain simulate free --method DOP853 --rtol 1e-11 --atol 1e-13\n"
    "  closedchain simulate my_scenario.toml --params robot.toml --dt 0.002\n"
    "  closedchain simulate --example delta --out out/delta\n"
    "  closedchain simulate --model my_linkage.py:build --duration 2 --out out/mine",
    "reproduce": "example:\n  closedchain reproduce --out out/paper",
    "examples": "example:\n  closedchain examples\n"
    "  closedchain simulate --example four_bar --out out/fb",
    "workspace": "example:\n  closedchain workspace --resolution 60 --out out/atlas",
    "scenario": "example:\n  closedchain scenario show paper > my_paper.toml",
    "sweep": "example:\n  closedchain sweep study.toml --workers 2 --out out/study\n"
             "  closedchain sweep study.toml --params robot.toml --dry-run\n"
             "  closedchain sweep study.toml --scheduler tcp://10.0.0.5:8786\n"
             "(a sweep file: [sweep] scenario = ..., [[sweep.axis]] path = ..., values = "
             "[...]; see the README)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="closedchain",
        description="Model, analyse, simulate and control parallel robots with closed "
        "kinematic chains on the attractive manifold of admissible states.",
        epilog="example:\n  closedchain reproduce --out out/paper",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"closedchain {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_, epilog=EPILOG[name],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("--params", metavar="FILE.toml", help="robot parameter file "
                       "(default: the reference robot of robot.md)")
        return p

    p = add("model", "print one arm's equations of motion, the assembled dimensions and "
            "the constraint equations")
    p.add_argument("--format", choices=("text", "latex", "json"), default="text")
    p.set_defaults(func=cmd_model)

    p = add("analyze", "run the constraint dynamics algorithm and report the manifold N")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("--example", metavar="NAME",
                   help="analyse a gallery mechanism at its start (closedchain examples)")
    p.add_argument("--model", metavar="FILE.py:FUNCTION",
                   help="analyse your own mechanism (see simulate --model)")
    p.set_defaults(func=cmd_analyze)

    try:
        from closedchain.simulation import cli_support
    except ImportError:  # pragma: no cover - simulation not installed
        pass
    else:
        cli_support.add_commands(add)
    return parser


def np_linalg_error() -> type[Exception]:
    import numpy as np

    return np.linalg.LinAlgError


EXIT_SIGNAL = {"SIGINT": 130, "SIGTERM": 143}


def _on_signal(signum: int, frame: object) -> None:
    """SIGINT / SIGTERM: stop where the run is (its samples so far are written)."""
    import signal

    from closedchain.errors import Interrupted

    raise Interrupted(signal.Signals(signum).name)


def _joined_numbers(argv: Sequence[str]) -> list[str]:
    """``--rtol -1e-9`` as ``--rtol=-1e-9``: argparse reads ``-1e-9`` as an option, the
    number's own check then says what is wrong with it."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in _NUMBER_OPTIONS:
            nxt = next(it, None)
            if nxt is None:
                out.append(arg)
                break
            if nxt.startswith("-") and _is_number(nxt):
                out.append(f"{arg}={nxt}")
                continue
            out += [arg, nxt]
            continue
        out.append(arg)
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: SIGINT/SIGTERM stop a run where it is while this runs (the
    caller's handlers are put back after)."""
    import signal

    old: list[tuple[signal.Signals, Any]] = []
    try:
        for signum in (signal.SIGTERM, signal.SIGINT):
            old.append((signum, signal.signal(signum, _on_signal)))
    except ValueError:  # not the main thread: keep the caller's handlers
        pass
    try:
        return _main(argv)
    finally:
        for signum, handler in old:
            signal.signal(signum, handler)


def _main(argv: Sequence[str] | None) -> int:
    from closedchain.errors import InterruptedRun

    try:
        parser = build_parser()
        args = parser.parse_args(_joined_numbers(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # --help, --version, or a usage error (already printed)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USER_ERROR
    except KeyboardInterrupt as exc:
        print("closedchain: interrupted", file=sys.stderr)
        return EXIT_SIGNAL.get(getattr(exc, "signal", "SIGINT"), 130)
    try:
        return int(args.func(args) or 0)
    except InterruptedRun as exc:  # the partial results are written
        print(f"closedchain: {str(exc).rstrip()}", file=sys.stderr)
        return EXIT_SIGNAL.get(exc.signal, 130)
    except SimulationError as exc:
        print(f"closedchain: error: {str(exc).rstrip()}", file=sys.stderr)
        return EXIT_SIMULATION
    except ClosedChainError as exc:
        msg = str(exc).rstrip()
        print(f"closedchain: error: {msg}", file=sys.stderr)
        return EXIT_USER_ERROR
    except (ArithmeticError, np_linalg_error()) as exc:  # overflow, singular matrices
        print(f"closedchain: error: numerical failure ({type(exc).__name__}: {exc}); are "
              "the parameters in SI units and of a sensible size?", file=sys.stderr)
        return EXIT_SIMULATION
    except BrokenPipeError:  # before OSError: `closedchain model | head` is not an error
        return 0
    except OSError as exc:  # unwritable output folder, full disk, ...
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"closedchain: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as exc:  # outside a run (start-up, writing): nothing half-done
        print("closedchain: interrupted", file=sys.stderr)
        return EXIT_SIGNAL.get(getattr(exc, "signal", "SIGINT"), 130)
    except Exception as exc:  # noqa: BLE001 - last line of defence: no traceback
        from closedchain.cache import env_flag

        if env_flag("CLOSEDCHAIN_DEBUG"):
            raise
        print(f"closedchain: internal error: {type(exc).__name__}: {exc} "
              "(set CLOSEDCHAIN_DEBUG=1 for a traceback and please report it)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
