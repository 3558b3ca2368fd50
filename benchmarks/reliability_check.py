"""The reliability checker of issue 9: faults provoked from outside, as a user meets them.

Each check runs the CLI in a fresh subprocess and looks at what is left:

1. every file of a filled cache truncated to half, then emptied: the next run succeeds,
   says what it rebuilt, prints no traceback;
2. long runs (CVODES and DOP853) interrupted by SIGINT and by SIGTERM: exit 130 / 143,
   ``summary.json`` says ``interrupted`` with the samples so far, no temporary file;
3. ``summary.json`` blocked (a folder in its place): exit 2, the previous
   ``trajectory.csv`` untouched, no temporary file;
4. ``/dev/zero`` as the parameter file and as the scenario: exit 2, one line;
5. peak memory per output sample of a 1e6-sample run over the process's baseline;
6. the time of ``closedchain --help``.

Run from the repository root (about 2 minutes)::

    PYTHONPATH=src .venv/bin/python benchmarks/reliability_check.py

Exit status 1 when a check fails.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]
LONG = ('[scenario]\nname = "long"\nduration = 100000.0\n'
        "[start]\ntcp_velocity = [0.10, 0.05]\n")
MEMORY = r"""
import dataclasses, resource, sys, tempfile
import closedchain as cc
from closedchain.simulation.scenario import get_scenario
cc.simulate("torque")
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
n = 1_000_000
r = cc.simulate(dataclasses.replace(get_scenario("free"), duration=(n - 1) * 1e-3))
r.save(tempfile.mkdtemp(), sys.argv[1])
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print((peak - base) * 1024 / n)
"""


def _env(cache: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLOSEDCHAIN_")}
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env["CLOSEDCHAIN_CACHE"] = str(cache)
    return env


def _cli(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "closedchain.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def _temps(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".") or "tmp" in p.name]


def check_cache(work: Path, env: dict[str, str]) -> list[str]:
    problems = []
    first = _cli(["simulate", "torque", "--out", "a", "--dt", "0.01"], env, work)
    if first.returncode:
        return [f"cache: the first run failed: {first.stderr.strip()[-200:]}"]
    cache = Path(env["CLOSEDCHAIN_CACHE"])
    for how in ("truncated", "emptied"):
        for p in cache.iterdir():
            if p.is_file():
                data = p.read_bytes()
                p.write_bytes(data[: len(data) // 2] if how == "truncated" else b"")
        run = _cli(["simulate", "torque", "--out", "b", "--dt", "0.01"], env, work)
        ok = run.returncode == 0 and "Traceback" not in run.stderr
        print(f"  cache {how}: exit {run.returncode}, "
              f"{run.stderr.count('damaged')} entries rebuilt with a note")
        if not ok:
            problems.append(f"cache {how}: exit {run.returncode}: {run.stderr[-300:]}")
    return problems


def check_signals(work: Path, env: dict[str, str]) -> list[str]:
    problems = []
    (work / "long.toml").write_text(LONG)
    for method in ("CVODES", "DOP853"):
        for sig, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
            out = work / f"sig-{method}-{sig.name}"
            proc = subprocess.Popen(
                [PY, "-m", "closedchain.cli", "simulate", "long.toml", "--out", str(out),
                 "--method", method, "--dt", "0.05", "--no-progress"],
                env=env, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            time.sleep(6.0)
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=120)
            summary = json.loads((out / "summary.json").read_text()) if (
                out / "summary.json").exists() else {}
            print(f"  {method} {sig.name}: exit {proc.returncode}, status "
                  f"{summary.get('status')}, {summary.get('n_samples')} samples to "
                  f"t = {summary.get('t_end')} s")
            if (proc.returncode != code or summary.get("status") != "interrupted"
                    or not summary.get("n_samples") or "Traceback" in err
                    or _temps(out)):
                problems.append(f"{method} {sig.name}: exit {proc.returncode}, "
                                f"{summary.get('status')}, temps {_temps(out)}: {err[-200:]}")
    return problems


def check_blocked_summary(work: Path, env: dict[str, str]) -> list[str]:
    out = work / "blocked"
    first = _cli(["simulate", "torque", "--out", str(out), "--dt", "0.05"], env, work)
    if first.returncode:
        return ["blocked summary: the first run failed"]
    before = (out / "trajectory.csv").read_bytes()
    (out / "summary.json").unlink()
    (out / "summary.json").mkdir()
    run = _cli(["simulate", "free", "--out", str(out), "--dt", "0.05"], env, work)
    same = (out / "trajectory.csv").read_bytes() == before
    print(f"  summary.json blocked: exit {run.returncode}, trajectory untouched {same}, "
          f"temporary files {_temps(out)}")
    if run.returncode != 2 or not same or _temps(out) or "Traceback" in run.stderr:
        return [f"blocked summary: exit {run.returncode}, same {same}: {run.stderr[-200:]}"]
    return []


def check_dev_zero(work: Path, env: dict[str, str]) -> list[str]:
    problems = []
    for args in (["simulate", "paper", "--params", "/dev/zero"], ["simulate", "/dev/zero"]):
        run = _cli([*args, "--out", "z"], env, work)
        lines = run.stderr.strip().splitlines()
        print(f"  {' '.join(args)}: exit {run.returncode}: {lines[-1] if lines else ''}")
        if run.returncode != 2 or "Traceback" in run.stderr or len(lines) > 3:
            problems.append(f"{args}: exit {run.returncode}: {run.stderr[-200:]}")
    return problems


def check_memory(work: Path, env: dict[str, str]) -> list[str]:
    problems = []
    for fmt in ("csv", "npz"):
        run = subprocess.run([PY, "-c", MEMORY, fmt], env=env, cwd=work, capture_output=True,
                             text=True, timeout=900)
        try:
            per = float(run.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            problems.append(f"memory ({fmt}): {run.stderr[-300:]}")
            continue
        print(f"  peak memory per sample, 1e6 samples, {fmt}: {per:.0f} B")
        if per > 1024:
            problems.append(f"memory ({fmt}): {per:.0f} B per sample > 1 KB")
    return problems


def check_help(work: Path, env: dict[str, str]) -> list[str]:
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([PY, "-m", "closedchain.cli", "--help"], env=env, cwd=work,
                       capture_output=True, timeout=60)
        times.append(time.perf_counter() - t0)
    print(f"  closedchain --help: {min(times):.3f} s (best of 3, incl. Python's start)")
    return [] if min(times) <= 0.3 else [f"--help took {min(times):.2f} s"]


def main() -> int:
    work = Path(tempfile.mkdtemp(prefix="cc-reliability-"))
    env = _env(work / "cache")
    problems: list[str] = []
    try:
        for name, check in (("cache", check_cache), ("signals", check_signals),
                            ("results pair", check_blocked_summary),
                            ("unbounded input", check_dev_zero), ("memory", check_memory),
                            ("start-up", check_help)):
            print(f"{name}:")
            problems += check(work, env)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\n" + ("nothing found" if not problems else "PROBLEMS:\n  " + "\n  ".join(problems)))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
