"""Reliability around the computation (issue 9): the cache, temporary folders, the results
pair, signals, start-up.

Each test provokes the fault itself (a damaged cache file, a blocked summary, a signal
delivered to the process) and checks what the user is left with.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import closedchain as cc
from closedchain.cli import main
from closedchain.errors import InterruptedRun
from closedchain.simulation import compiled, loop_cache
from closedchain.simulation import integrate as integrate_mod

PY = sys.executable


def _cli(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "closedchain.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLOSEDCHAIN_")}
    src = str(Path(cc.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


# --------------------------------------------------------------------------- cache
@pytest.mark.parametrize("damage", ["truncate", "empty"])
def test_a_damaged_cache_is_rebuilt_with_a_note(tmp_path, damage):
    """Every file of a filled cache truncated to half (or emptied): the next run in a
    fresh process rebuilds what it needs, says so, and gives the same trajectory."""
    cache = tmp_path / "cache"
    env = _env(CLOSEDCHAIN_CACHE=str(cache))
    first = _cli(["simulate", "torque", "--out", "a", "--dt", "0.01"], env, tmp_path)
    assert first.returncode == 0, first.stderr
    files = [p for p in cache.iterdir() if p.is_file()]
    assert any(p.suffix == ".so" for p in files) and any(p.suffix == ".txt" for p in files)
    for p in files:
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"")
    again = _cli(["simulate", "torque", "--out", "b", "--dt", "0.01"], env, tmp_path)
    assert again.returncode == 0, again.stderr
    assert "damaged" in again.stderr and "Traceback" not in again.stderr
    a = np.loadtxt(tmp_path / "a" / "trajectory.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "b" / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(a, b)


def test_no_cache_is_a_boolean_and_no_temporary_folder_is_left(tmp_path):
    cache, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    env = _env(CLOSEDCHAIN_CACHE=str(cache), CLOSEDCHAIN_NO_CACHE="0", TMPDIR=str(tmp))
    assert _cli(["simulate", "torque", "--out", "a", "--dt", "0.1"], env, tmp_path
                ).returncode == 0
    assert any(cache.glob("cc_loop-*.so"))  # "0" means: the cache is on
    env = _env(CLOSEDCHAIN_CACHE=str(tmp_path / "unused"), CLOSEDCHAIN_NO_CACHE="1",
               TMPDIR=str(tmp))
    done = _cli(["simulate", "torque", "--out", "b", "--dt", "0.1"], env, tmp_path)
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "unused").exists() or not any((tmp_path / "unused").iterdir())
    assert not list(tmp.iterdir())  # the process's build folder went with it


def test_a_failed_compilation_says_so_once(monkeypatch, capsys):
    from closedchain.descriptor import compile as comp

    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    monkeypatch.setattr(comp, "_warned_compile", False)
    monkeypatch.setattr(comp.shutil, "which", lambda name: "/bin/false")
    import casadi as ca

    x = ca.SX.sym("x")
    fn = comp.compile_function(ca.Function("cc_test_fail_once", [x], [x * 3.0]))
    assert isinstance(fn, comp.VMFunction) and fn(2.0)[0][0] == 6.0
    comp.compile_function(ca.Function("cc_test_fail_twice", [x], [x * 4.0]))
    err = capsys.readouterr().err
    assert err.count("C compilation failed") == 1 and "virtual machine" in err


# --------------------------------------------------------------------------- results
def test_a_failed_summary_leaves_the_previous_pair_untouched(tmp_path):
    res = cc.simulate("torque", dt=0.05)
    res.save(tmp_path)
    before = (tmp_path / "trajectory.csv").read_bytes()
    (tmp_path / "summary.json").unlink()
    (tmp_path / "summary.json").mkdir()  # cannot be replaced by a file
    other = cc.simulate("free", dt=0.05)
    with pytest.raises(OSError):
        other.save(tmp_path)
    assert (tmp_path / "trajectory.csv").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "trajectory.csv"]


def test_npz_holds_the_same_columns_as_the_csv(tmp_path):
    res = cc.simulate("paper", dt=0.01)
    res.save(tmp_path / "c")
    res.save(tmp_path / "n", "npz")
    names, data = res.columns()
    csv = np.loadtxt(tmp_path / "c" / "trajectory.csv", delimiter=",", skiprows=1)
    npz = np.load(tmp_path / "n" / "trajectory.npz")
    assert list(npz) == names
    np.testing.assert_array_equal(np.column_stack([npz[k] for k in names]), csv)
    np.testing.assert_array_equal(csv, data)  # repr: every float exact


# --------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("method", ["CVODES", "DOP853"])
def test_a_signal_mid_run_writes_the_samples_so_far(tmp_path, monkeypatch, sig, code, method):
    """The signal is delivered to this process when the run starts the piece after t = 2 s
    (the CLI's handlers are installed by main): that piece is finished, then the run
    stops: exit 130/143, status "interrupted", the samples up to that piece's end, no
    temporary file."""
    scen = tmp_path / "long.toml"
    scen.write_text('[scenario]\nname = "long"\nduration = 50.0\n'
                    "[start]\ntcp_velocity = [0.10, 0.05]\n")
    sent = []
    if method == "CVODES":
        real = compiled._Runner.__call__

        def runner(self, x, par, n, m):
            if par[-2] >= 2.0 and not sent:  # the chunk that starts at t >= 2 s
                sent.append(float(par[-2]))
                os.kill(os.getpid(), sig)
            return real(self, x, par, n, m)

        monkeypatch.setattr(compiled._Runner, "__call__", runner)
        monkeypatch.setattr(compiled, "CHUNK_SAMPLES", 150)
    else:
        monkeypatch.setattr(integrate_mod, "PIECE_SAMPLES", 150)
        real_ivp = integrate_mod.solve_ivp

        def ivp(fun, span, *a, **kw):
            if span[0] >= 2.0 and not sent:
                sent.append(float(span[0]))
                os.kill(os.getpid(), sig)
            return real_ivp(fun, span, *a, **kw)

        monkeypatch.setattr(integrate_mod, "solve_ivp", ivp)
    loop_cache.clear()
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        rc = main(["simulate", str(scen), "--out", str(tmp_path / "o"), "--method", method,
                   "--dt", "0.01", "--no-progress"])
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    assert sent and rc == code
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and signal.Signals(sig).name in summary["error"]
    data = np.loadtxt(tmp_path / "o" / "trajectory.csv", delimiter=",", skiprows=1)
    assert sent[0] < data[-1, 0] <= sent[0] + 150 * 0.01 + 1e-9  # one piece (<= 150) more
    assert data.shape[0] == summary["n_samples"] and summary["t_end"] == data[-1, 0]
    np.testing.assert_allclose(data[:, 0], np.arange(data.shape[0]) * 0.01, atol=1e-9)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["summary.json",
                                                                  "trajectory.csv"]


def test_the_library_gets_an_interrupted_run_with_its_partial_trajectory(monkeypatch):
    monkeypatch.setattr(compiled, "CHUNK_SAMPLES", 200)
    real = compiled._Runner.__call__

    def runner(self, x, par, n, m):
        if par[-2] >= 0.5:
            raise KeyboardInterrupt
        return real(self, x, par, n, m)

    monkeypatch.setattr(compiled._Runner, "__call__", runner)
    with pytest.raises(InterruptedRun) as err:
        cc.simulate("free")
    part = err.value.partial
    assert part.settings["status"] == "interrupted"
    assert part.summary()["status"] == "interrupted"
    # the chunks start at 0, 0.199, 0.399, 0.599 s: the last before 0.5 s ends at 0.599 s
    assert part.t[-1] == pytest.approx(0.599, abs=1e-12)
    assert part.t.size == 600 and np.all(np.diff(part.t) > 0)


# --------------------------------------------------------------------------- start-up
def test_help_and_version_import_no_numerical_package(tmp_path):
    code = ("import sys\nfrom closedchain.cli import main\n"
            "for a in (['--help'], ['--version'], ['simulate', '--help']):\n"
            "    try:\n        main(a)\n    except SystemExit:\n        pass\n"
            "heavy = [m for m in ('numpy', 'scipy', 'casadi', 'sympy', 'matplotlib') "
            "if m in sys.modules]\nprint('HEAVY', heavy)\n")
    done = subprocess.run([PY, "-c", code], env=_env(), capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert "HEAVY []" in done.stdout, done.stdout + done.stderr


# --------------------------------------------------------------------------- bad values
def test_input_files_are_read_with_a_bound(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    for argv, needle in ((["simulate", "paper", "--params", "/dev/zero"], "not a regular file"),
                         (["simulate", "/dev/zero"], "not a regular file"),
                         (["simulate", str(big)], "too big for a scenario file")):
        assert main([*argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err


def test_tiny_masses_are_refused_naming_the_key(tmp_path, capsys):
    from closedchain.params import dumps_parameters

    text = dumps_parameters(cc.default_parameters()).replace("    0.6,\n", "    1e-300,\n", 1)
    (tmp_path / "p.toml").write_text(text)
    assert main(["simulate", "free", "--params", str(tmp_path / "p.toml"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "robot.arms[1].masses" in err and "1e-300" in err and "Traceback" not in err


def test_a_run_bigger_than_the_memory_is_refused_before_integrating(monkeypatch):
    from closedchain.errors import SettingsError
    from closedchain.simulation import core

    monkeypatch.setattr(core, "available_memory", lambda: 50_000_000)  # 50 MB
    with pytest.raises(SettingsError, match=r"need about 0.1 GB.*increase dt"):
        mech = cc.robot_mechanism(cc.default_parameters())
        cc.simulate(mech, duration=100.0, q=np.zeros(6), dt=1e-3)


def test_a_closed_loop_for_another_run_is_refused():
    from closedchain.errors import SettingsError
    from closedchain.simulation.simulate import build_closed_loop

    cl = build_closed_loop(cc.default_parameters())
    with pytest.raises(SettingsError, match="without the TCP controller"):
        cc.simulate("paper", closed_loop=cl)
    with pytest.raises(SettingsError, match="other robot parameters"):
        cc.simulate("free", cc.default_parameters(4), closed_loop=cl)
    assert cc.simulate("free", closed_loop=cl, dt=0.1).t.size == 11


def test_builtin_scenarios_cannot_be_changed_by_a_caller():
    from closedchain.simulation.scenario import S3, get_scenario

    with pytest.raises(TypeError):
        S3.controller.path[0]["line"] = 0.5
    assert get_scenario("paper").controller.path[0]["line"] == 0.06


def test_plotting_leaves_the_callers_backend(tmp_path):
    code = ("import matplotlib\nmatplotlib.use('svg')\nimport closedchain as cc\n"
            f"cc.simulate('paper', dt=0.02).plot({str(tmp_path)!r})\n"
            "print('BACKEND', matplotlib.get_backend())\n")
    done = subprocess.run([PY, "-c", code], env=_env(), capture_output=True, text=True,
                          timeout=120)
    assert "BACKEND svg" in done.stdout, done.stderr
    assert (tmp_path / "fig3_robot.png").stat().st_size > 1000


def test_concurrent_cold_builds_share_one_cache_safely(tmp_path):
    """Two processes build the same robot at the same time into one empty cache: both
    finish, with the same trajectory, and the cache holds whole entries only."""
    cache = tmp_path / "cache"
    env = _env(CLOSEDCHAIN_CACHE=str(cache))
    procs = [subprocess.Popen([PY, "-m", "closedchain.cli", "simulate", "torque", "--out",
                               f"o{i}", "--dt", "0.01"], env=env, cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    a, b = (np.loadtxt(tmp_path / f"o{i}" / "trajectory.csv", delimiter=",", skiprows=1)
            for i in range(2))
    np.testing.assert_array_equal(a, b)
    assert not [p for p in cache.iterdir() if p.name.startswith(("tmp", "."))]
    for lib in cache.glob("*.so"):
        import hashlib

        want = (lib.with_name(lib.name + ".sha256")).read_text().strip()
        assert hashlib.sha256(lib.read_bytes()).hexdigest() == want


def test_a_pole_shape_error_of_a_scenario_names_its_file_and_key(tmp_path, capsys):
    scen = tmp_path / "poles.toml"
    scen.write_text('[scenario]\nname = "p"\nduration = 1.0\n[controller]\n'
                    "tracking_poles = [-5.0, -4.0, -3.0]\n[[controller.path]]\nline = 0.02\n")
    assert main(["simulate", str(scen), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{scen}: controller.tracking_poles = [-5.0, -4.0, -3.0]" in err


def test_a_failed_figure_write_names_the_figure_not_a_temporary_file(tmp_path, capsys):
    (tmp_path / "fig3_robot.png").mkdir()  # the figure's place is taken by a folder
    assert main(["simulate", "paper", "--out", str(tmp_path), "--plot", "--dt", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "fig3_robot.png" in err and ".tmp" not in err


def test_a_start_state_of_the_wrong_length_is_a_settings_error():
    from closedchain.errors import ModelError, SettingsError
    from closedchain.examples import four_bar

    mech = four_bar.mechanism()
    with pytest.raises(SettingsError, match=r"2 coordinates given, the mechanism has 3") as e:
        cc.simulate(mech, duration=0.1, q=[1.0, 2.0])
    assert isinstance(e.value, ModelError)  # handlers of either kind catch it


def test_ctrl_c_during_start_up_is_one_line(monkeypatch, capsys):
    import closedchain.cli as cli

    def interrupted() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert main(["simulate", "paper"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "closedchain: interrupted"


def test_a_scenario_built_in_python_is_checked():
    from closedchain.errors import ScenarioError
    from closedchain.simulation.scenario import ControllerSpec, Scenario

    with pytest.raises(ScenarioError, match="duration=-1.0"):
        Scenario("x", -1.0)
    with pytest.raises(ScenarioError, match="torques or a controller, not both"):
        Scenario("x", 1.0, torques=(0.1, 0.2, 0.3), controller=ControllerSpec())
    with pytest.raises(ScenarioError, match="ControllerSpec.tracking_poles"):
        ControllerSpec(tracking_poles=(5.0,))


def test_a_pole_count_that_fits_no_chain_is_a_settings_error():
    from closedchain.errors import SettingsError

    mech = cc.robot_mechanism(cc.default_parameters())
    with pytest.raises(SettingsError, match=r"coupling_poles = \[-1.0, -2.0, -3.0\] does not "
                                            "fit a chain of order 2"):
        cc.simulate(mech, duration=0.1, q=mech.default_state[:6],
                    coupling_poles=[-1.0, -2.0, -3.0])


def test_a_cold_build_keeps_the_working_directory_and_clears_killed_builds(tmp_path,
                                                                           monkeypatch):
    import casadi as ca

    from closedchain.descriptor import compile as comp

    monkeypatch.setenv("CLOSEDCHAIN_CACHE", str(tmp_path))
    stale = tmp_path / "tmpkilledbuild"
    stale.mkdir()
    os.utime(stale, (0, 0))  # a build folder left by a killed process, long ago
    monkeypatch.setattr(os, "chdir", lambda *_: pytest.fail("the build changed directory"))
    x = ca.SX.sym("x")
    fn = comp.compile_function(ca.Function("cc_test_cwd", [x], [x + 1.0]))
    assert isinstance(fn, comp.NativeFunction) and fn(1.0)[0][0] == 2.0
    assert not stale.exists()


def test_a_numerical_failure_exits_3(monkeypatch, capsys, tmp_path):
    import closedchain.simulation.simulate as sim

    def overflow(*a, **k):
        raise OverflowError("math range error")

    monkeypatch.setattr(sim, "_simulate_robot", overflow)
    assert main(["simulate", "free", "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert "numerical failure" in err and "Traceback" not in err


def test_main_puts_the_callers_signal_handlers_back():
    """In-process callers of ``main`` (scripts, notebooks, the tests) keep their own
    SIGINT/SIGTERM handlers after it returns."""
    import signal

    from closedchain.cli import main

    def mine(signum, frame):  # pragma: no cover - never called
        pass

    before = signal.signal(signal.SIGTERM, mine)
    try:
        assert main(["examples"]) == 0
        assert signal.getsignal(signal.SIGTERM) is mine
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGTERM, before)
