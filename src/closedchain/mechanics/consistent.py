"""A consistent start: a state on N near a guess (Newton on the restrictions).

For a mechanism the restrictions of the constraint dynamics algorithm (paper
§3.2) are the closures themselves at two levels: the position-level closures
``h(q) = 0``, and at the velocity level their time derivatives
``h' = dh/dq q'(q, u)`` together with the velocity-level closures
``g(q, u) = 0``.  From the guess, Gauss-Newton with minimum-norm steps and a
backtracking line search (a step is halved until the residual decreases, so
the iteration stays near the guess instead of jumping to another assembly)
moves

1. the free coordinates until ``h`` vanishes,
2. then the free speeds until ``h'`` and ``g`` vanish (linear in the speeds:
   one step),

holding the named coordinates and speeds at their guessed values.  All the
closure equations are used, so a redundant closure needs no special care (the
minimum-norm steps handle its dependent rows).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from closedchain.errors import ModelError

#: Newton stops when the restrictions are below this, relative to 1 + |x| (round-off) ...
STOP_TOL = 1e-15
#: ... or when its steps stop shrinking; it has found a state on N when they are below this
ACCEPT_TOL = 1e-11
MAX_ITERATIONS = 60
#: a line search halves a step at most this many times
MAX_HALVINGS = 30


def _norm(r: np.ndarray) -> float:
    return float(np.max(np.abs(r), initial=0.0)) if np.all(np.isfinite(r)) else np.inf


def _newton(f: ca.Function, j: ca.Function, x: np.ndarray, p: np.ndarray,
            free: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Damped Gauss-Newton with minimum-norm steps in the ``free`` entries, to round-off."""
    x = x.copy()
    r = np.array(f(x, p)).ravel()
    last_step = np.inf
    for _ in range(MAX_ITERATIONS):
        size = _norm(r)
        scale = 1.0 + np.max(np.abs(x))
        if size <= STOP_TOL * scale:
            break
        jac = np.array(j(x, p))[:, free]
        if not np.all(np.isfinite(jac)):
            break
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        norm = float(np.max(np.abs(step), initial=0.0))
        if norm >= last_step and size <= ACCEPT_TOL * scale:
            break  # quadratic convergence is over: what is left is round-off
        alpha = 1.0
        for _ in range(MAX_HALVINGS):
            trial = x.copy()
            trial[free] += alpha * step
            r_trial = np.array(f(trial, p)).ravel()
            if _norm(r_trial) < size:
                break
            alpha *= 0.5
        else:
            break  # no descent along the Newton direction: a local minimum of |r|
        x, r, last_step = trial, r_trial, alpha * norm
    return x, r


def _position_and_velocity_closures(mech: Any) -> tuple[ca.SX, ca.SX, list[str], list[str]]:
    """``(h, [h'; g])`` and the names of their rows."""
    s = mech.system
    nq = mech.n_coordinates
    levels = mech.constraint_levels
    pos = [i for i, lv in enumerate(levels) if lv == "position"]
    vel = [i for i, lv in enumerate(levels) if lv != "position"]
    h = s.c[pos] if pos else ca.SX(0, 1)
    qdot = mech.qdot if mech.qdot is not None else s.x[nq:]
    rates = ca.mtimes(ca.jacobian(h, s.x[:nq]), qdot) if pos else ca.SX(0, 1)
    g = s.c[vel] if vel else ca.SX(0, 1)
    names_h = [mech.constraints[i] for i in pos]
    names_v = [f"d/dt {n}" for n in names_h] + [mech.constraints[i] for i in vel]
    return h, ca.vertcat(rates, g), names_h, names_v


def consistent_state(
    mech: Any,
    q: Any = None,
    u: Any = None,
    keep: Sequence[Any] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """``(q, u)`` on the manifold N of admissible states, near the guess.

    Parameters
    ----------
    mech : Mechanism
    q, u : sequence or mapping
        The guess (mechanism order, or by name; missing entries are 0).
    keep : sequence of str (or the sympy symbols)
        Coordinates and speeds held at their guessed values.

    Raises
    ------
    ModelError
        An unknown name in ``keep``, or no state on N near the guess (the
        message names the restriction that does not vanish and its value).
    """
    x = mech.state(q, u, default_q=True)
    names = mech.state_names
    keep_names = [mech._key_name(k) for k in keep]
    unknown = [k for k in keep_names if k not in names]
    if unknown:
        raise ModelError(f"{mech.name}: keep = {unknown}: not coordinates or speeds "
                         f"(coordinates {', '.join(mech.coordinates)}; speeds "
                         f"{', '.join(mech.speeds)})")
    held = {names.index(k) for k in keep_names}
    s = mech.system
    nq = mech.n_coordinates
    h, hv, names_h, names_v = _position_and_velocity_closures(mech)
    for expr, rows, variables in ((h, names_h, range(nq)), (hv, names_v,
                                                            range(nq, s.state_dim))):
        if expr.numel() == 0:
            continue
        free = [i for i in variables if i not in held]
        f = ca.Function("phi", [s.x, s.p], [expr])
        j = ca.Function("jphi", [s.x, s.p], [ca.jacobian(expr, s.x)])
        r = np.array(f(x, s.p_value)).ravel()
        if free:
            x, r = _newton(f, j, x, s.p_value, free)
        bad = int(np.argmax(np.abs(np.nan_to_num(r, nan=np.inf))))
        if not np.abs(r[bad]) <= ACCEPT_TOL * (1.0 + np.max(np.abs(x))):
            held_txt = f" with {', '.join(keep_names)} held" if keep_names else ""
            raise ModelError(
                f"{mech.name}: no consistent state near the guess{held_txt}: restriction "
                f"'{rows[bad]}' stays at {r[bad]:.3g} (try another guess, or hold fewer "
                "coordinates)")
    return mech.split(x)
