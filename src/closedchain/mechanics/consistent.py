"""A consistent start: a state on N near a guess (Newton on the restrictions).

The restrictions of the constraint dynamics algorithm (paper §3.2) -- the
closures ``c``, their derivatives ``c'``, ... -- vanish exactly on N.  From a
guess, Gauss-Newton with minimum-norm steps moves the free coordinates until
the position-level restrictions vanish, then the free speeds until the
velocity-level ones do (linear in the speeds for a mechanism: one or two
steps).  Named coordinates and speeds are held at their guessed values.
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
MAX_ITERATIONS = 50


def _newton(f: ca.Function, j: ca.Function, x: np.ndarray, p: np.ndarray,
            free: list[int]) -> tuple[np.ndarray, np.ndarray, int]:
    """Gauss-Newton with minimum-norm steps in the ``free`` entries, run to round-off."""
    x = x.copy()
    last = np.inf
    for it in range(MAX_ITERATIONS):
        r = np.array(f(x, p)).ravel()
        if not np.all(np.isfinite(r)):
            break
        size = np.max(np.abs(r), initial=0.0)
        if size <= STOP_TOL * (1.0 + np.max(np.abs(x))):
            return x, r, it
        jac = np.array(j(x, p))[:, free]
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        norm = float(np.max(np.abs(step), initial=0.0))
        if norm >= last and size <= ACCEPT_TOL * (1.0 + np.max(np.abs(x))):
            return x, r, it  # quadratic convergence is over: this is round-off
        x[free] += step
        last = norm
        if not np.all(np.isfinite(x)):
            break
    return x, np.array(f(x, p)).ravel(), MAX_ITERATIONS


def consistent_state(
    mech: Any,
    q: Any = None,
    u: Any = None,
    keep: Sequence[str] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """``(q, u)`` on the manifold N of admissible states, near the guess.

    Parameters
    ----------
    mech : Mechanism
    q, u : sequence or mapping
        The guess (mechanism order, or by name; missing entries are 0).
    keep : sequence of str
        Names of coordinates and speeds held at their guessed values.

    Raises
    ------
    ModelError
        An unknown name in ``keep``, or no state on N near the guess (the
        message names the restriction that does not vanish and its value).
    """
    from closedchain.cda.algorithm import constraint_dynamics
    from closedchain.errors import RankConditionError

    x = mech.state(q, u, default_q=True)
    names = mech.state_names
    unknown = [k for k in keep if k not in names]
    if unknown:
        raise ModelError(f"{mech.name}: keep = {unknown}: not coordinates or speeds "
                         f"(coordinates {', '.join(mech.coordinates)}; speeds "
                         f"{', '.join(mech.speeds)})")
    held = {names.index(k) for k in keep}
    try:
        cda = constraint_dynamics(mech.system, x, strict=False)
    except RankConditionError as exc:
        raise ModelError(f"{mech.name}: no consistent state near the guess: {exc}") from None
    s = mech.system
    nq = mech.n_coordinates
    restr = cda.restrictions
    levels = cda.speed_dependent or tuple(True for _ in restr)
    stages = [([i for i, dep in enumerate(levels) if not dep], range(nq)),
              ([i for i in range(len(restr))], range(nq, s.state_dim))]
    if s.n_coordinates is None:
        stages = [(list(range(len(restr))), range(s.state_dim))]
    for rows, variables in stages:
        if not rows:
            continue
        free = [i for i in variables if i not in held]
        phi = ca.vertcat(*[restr[i].expr for i in rows])
        f = ca.Function("phi", [s.x, s.p], [phi])
        j = ca.Function("jphi", [s.x, s.p], [ca.jacobian(phi, s.x)])
        r = np.array(f(x, s.p_value)).ravel()
        if free:
            x, r, _ = _newton(f, j, x, s.p_value, free)
        bad = int(np.argmax(np.abs(r))) if r.size else 0
        if r.size and not np.abs(r[bad]) <= ACCEPT_TOL * (1.0 + np.max(np.abs(x))):
            held_txt = f" with {', '.join(keep)} held" if keep else ""
            raise ModelError(
                f"{mech.name}: no consistent state near the guess{held_txt}: restriction "
                f"'{restr[rows[bad]].name}' stays at {r[bad]:.3g} after {MAX_ITERATIONS} "
                "Newton steps (try another guess, or hold fewer coordinates)")
    return mech.split(x)
