"""A backlash-free prestress policy for the redundant drive (issue 10, beyond paper §4).

The prestress output ``y3 = sum tau`` (paper eq. 28) is internal: it does not change
the motion, and the drive torques are affine in it, ``tau = tau0 + g y3`` (the
linearizing controller solves a linear system whose right-hand side holds ``y3``).
Backlash-free means every drive keeps its sign with a margin, ``s_i tau_i >= margin``;
of the prestress values that achieve it, the policy takes the one with the smallest
``||tau||_2``.  With one redundant drive this is a clipped scalar in closed form:

* each drive bounds ``y3``: ``s_i (tau0_i + g_i y3) >= margin`` is ``y3 >= L_i`` where
  ``s_i g_i > 0`` and ``y3 <= U_i`` where ``s_i g_i < 0``;
* the unconstrained optimum ``y_free = -(g . tau0) / (g . g)`` is clipped to
  ``[max L_i, min U_i]``;
* where that interval is empty no prestress meets the margin; the policy then takes the
  value with the best achievable margin, ``max_y min_i s_i (tau0_i + g_i y)``, at the
  crossing of a rising and a falling constraint line (all pairs are tried).

Everything is a CasADi expression of the state (and the reference), so the policy runs
inside the compiled right-hand side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca

from closedchain.errors import ScenarioError

#: a very large number standing for "no bound" in the CasADi expressions
_BIG = 1e300


@dataclass(frozen=True)
class PrestressPolicy:
    """``kind = "backlash-free"``: ``signs[i] * tau_i >= margin`` with the smallest torques.

    ``strict``: a run where no prestress meets the margin stops (else it goes on with the
    best achievable value and says where).
    """

    margin: float
    signs: tuple[float, ...]
    strict: bool = False
    kind: str = "backlash-free"

    def __post_init__(self) -> None:
        if self.kind != "backlash-free":
            raise ScenarioError(f"prestress_policy.kind {self.kind!r}: the one policy is "
                                "'backlash-free'")
        if not (isinstance(self.margin, int | float) and math.isfinite(self.margin)
                and self.margin >= 0):
            raise ScenarioError(f"prestress_policy.margin {self.margin!r}: a number >= 0 "
                                "(N m)")
        signs = tuple(float(s) for s in self.signs)
        if not signs or any(s not in (1.0, -1.0) for s in signs):
            raise ScenarioError(f"prestress_policy.signs {self.signs!r}: one +1 or -1 per "
                                "drive")
        object.__setattr__(self, "signs", signs)
        object.__setattr__(self, "margin", float(self.margin))

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], where: str = "prestress_policy"
                  ) -> PrestressPolicy:
        unknown = set(spec) - {"kind", "margin", "signs", "strict"}
        if unknown:
            raise ScenarioError(f"{where}: unknown key(s) {sorted(unknown)} (kind, margin, "
                                "signs, strict)")
        if "margin" not in spec or "signs" not in spec:
            raise ScenarioError(f"{where}: give margin (N m) and signs (one +1/-1 per drive)")
        strict = spec.get("strict", False)
        if not isinstance(strict, bool):
            raise ScenarioError(f"{where}.strict: true or false")
        try:
            return cls(margin=spec["margin"], signs=tuple(spec["signs"]), strict=strict,
                       kind=str(spec.get("kind", "backlash-free")))
        except ScenarioError as exc:  # its message names prestress_policy.<key>
            raise ScenarioError(str(exc).replace("prestress_policy", where, 1)) from None
        except TypeError:
            raise ScenarioError(f"{where}.signs: a list of +1/-1") from None


def backlash_free(tau0: ca.SX, g: ca.SX, signs: Sequence[float], margin: float
                  ) -> tuple[ca.SX, ca.SX]:
    """``(y3, achieved margin)`` of the policy for ``tau = tau0 + g y3`` (see the module)."""
    n = tau0.numel()
    k = [signs[i] * tau0[i] for i in range(n)]
    h = [signs[i] * g[i] for i in range(n)]
    lo, hi = ca.SX(-_BIG), ca.SX(_BIG)
    for i in range(n):
        bound = (margin - k[i]) / ca.if_else(h[i] == 0, 1.0, h[i])
        lo = ca.if_else(h[i] > 0, ca.fmax(lo, bound), lo)
        hi = ca.if_else(h[i] < 0, ca.fmin(hi, bound), hi)
    gg = ca.dot(g, g)
    y_free = -ca.dot(g, tau0) / ca.if_else(gg == 0, 1.0, gg)
    y_clip = ca.fmin(ca.fmax(y_free, lo), hi)

    def worst(y: ca.SX) -> ca.SX:
        return ca.mmin(ca.vertcat(*[k[i] + h[i] * y for i in range(n)]))

    best_y, best_val = y_clip, worst(y_clip)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            valid = ca.logic_and(h[i] > 0, h[j] < 0)
            y_ij = (k[j] - k[i]) / ca.if_else(valid, h[i] - h[j], 1.0)
            val = ca.if_else(valid, worst(y_ij), -_BIG)
            better = val > best_val
            best_y = ca.if_else(better, y_ij, best_y)
            best_val = ca.fmax(best_val, val)
    y = ca.if_else(lo <= hi, y_clip, best_y)
    return y, worst(y)


def backlash_free_many(tau0: ca.SX, g: ca.SX, signs: Sequence[float], margin: float
                       ) -> tuple[ca.SX, ca.SX]:
    """``(y, achieved margin)`` for ``tau = tau0 + G y`` with several redundant drives.

    The convex QP ``min ||tau0 + G y||^2`` subject to ``s_i tau_i >= margin`` is solved
    exactly by enumerating the active sets of at most ``m = len(y)`` constraints: each
    gives the equality-constrained least-squares point; the feasible one with the smallest
    objective is the optimum (the optimum is the stationary point of its own active set).
    Where none is feasible, the best achievable margin ``max_y min_i s_i tau_i`` is the
    linear programme's vertex among the sets of ``m + 1`` constraints held equal.
    """
    import itertools

    n, m = tau0.numel(), g.shape[1]
    s = ca.DM(list(signs))
    rows = [s[i] * g[i, :] for i in range(n)]  # s_i G_i y >= margin - s_i tau0_i
    rhs = [margin - s[i] * tau0[i] for i in range(n)]

    def margins(y: ca.SX) -> ca.SX:
        return ca.vertcat(*[s[i] * (tau0[i] + ca.mtimes(g[i, :], y)) for i in range(n)])

    best_y, best_obj = ca.SX.zeros(m), ca.SX(_BIG)
    for size in range(0, m + 1):
        for act in itertools.combinations(range(n), size):
            # KKT of min ||tau0 + G y||^2 with rows act held at equality
            kkt = ca.SX.zeros(m + size, m + size)
            kkt[:m, :m] = ca.mtimes(g.T, g)
            b = ca.SX.zeros(m + size)
            b[:m] = -ca.mtimes(g.T, tau0)
            for r, i in enumerate(act):
                kkt[m + r, :m] = rows[i]
                kkt[:m, m + r] = rows[i].T
                b[m + r] = rhs[i]
            det = ca.det(kkt)
            sol = ca.solve(kkt + ca.if_else(det == 0, 1.0, 0.0) * ca.SX.eye(m + size), b)
            y = sol[:m]
            feasible = ca.logic_and(det != 0, ca.mmin(margins(y)) >= margin - 1e-12)
            obj = ca.if_else(feasible, ca.sumsqr(tau0 + ca.mtimes(g, y)), _BIG)
            better = obj < best_obj
            best_y = ca.if_else(better, y, best_y)
            best_obj = ca.fmin(best_obj, obj)
    found = best_obj < _BIG / 2
    # the best achievable margin: vertices of max t s.t. s_i tau_i(y) >= t
    lp_y, lp_t = ca.SX.zeros(m), ca.SX(-_BIG)
    for act in itertools.combinations(range(n), m + 1):
        a = ca.SX.zeros(m + 1, m + 1)
        c = ca.SX.zeros(m + 1)
        for r, i in enumerate(act):
            a[r, :m] = rows[i]
            a[r, m] = -1.0
            c[r] = -s[i] * tau0[i]
        det = ca.det(a)
        sol = ca.solve(a + ca.if_else(det == 0, 1.0, 0.0) * ca.SX.eye(m + 1), c)
        y, t = sol[:m], sol[m]
        ok = ca.logic_and(det != 0, ca.mmin(margins(y)) >= t - 1e-12)
        better = ca.logic_and(ok, t > lp_t)
        lp_y = ca.if_else(better, y, lp_y)
        lp_t = ca.if_else(better, t, lp_t)
    y = ca.if_else(found, best_y, lp_y)
    return y, ca.mmin(margins(y))
