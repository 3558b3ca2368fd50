"""Any :class:`sympy.physics.mechanics.System` as a mechanism (paper §2, for any tree).

The system is cut open: every coordinate of ``system.q`` and every speed of
``system.u`` is an independent state (a ``q_ind``/``q_dep`` split is
ignored), and sympy's own :class:`~sympy.physics.mechanics.KanesMethod` gives
the tree's equations

    M(q) u' = f(q, u) + B_u(q, u) tau        (Kane's equations, loads included)
    M_k(q) q' = f_k(q, u)                     (kinematic differential equations)

Each closure stays an equation whose constraint force is a fictitious input:

* a holonomic closure ``h(q) = 0`` (``add_holonomic_constraints``) enters along
  its Jacobian expressed in the speeds, ``G_h = dh/dq dq'/du`` (through the
  kinematic differential equations);
* a velocity-level closure ``g(q, u) = 0`` (``add_nonholonomic_constraints``)
  along ``G_g = dg/du``;

so that ``M u' = f + B_u tau + G^T lambda`` and ``x1 = [q; u]``,
``x2 = lambda`` is the descriptor system (13)-(14).  ``M^-1`` is never formed:
each diagonal block of ``M`` (its connected components) is solved numerically
inside the compiled graph, ``M_k`` likewise.

The derivation is cached on disk by *structure*: the key is a hash of what
Kane's method consumes (velocities, inertias and loads expressed in the
inertial frame, kinematic equations, closures), with the constants kept as
symbols, so other numerical values reuse the cached model and compiled code.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from closedchain import __version__, cache
from closedchain.descriptor.system import InputAffineSystem
from closedchain.errors import ModelError
from closedchain.mechanics.mechanism import POSITION, VELOCITY, Mechanism, SymbolTable
from closedchain.mechanics.smooth import non_smooth_part

_FORMAT = "1"


def _name_of(sym: Any) -> str:
    func = getattr(sym, "func", None)
    if getattr(sym, "args", None) and func is not None and hasattr(func, "__name__"):
        return func.__name__
    return str(getattr(sym, "name", sym))


@dataclass
class _Spec:
    """What the system consists of, checked, in canonical form (no derivation yet)."""

    name: str
    frame: Any
    origin: Any
    q: list[Any]
    u: list[Any]
    kdes: list[Any]
    hol: list[Any]
    nonhol: list[Any]
    inputs: list[Any]
    bodies: list[Any]
    loads: list[Any]
    constants: list[Any]          # symbols, in parameter-vector order
    values: list[float]
    constraint_names: list[str]
    ingredients: list[Any] = field(default_factory=list)   # (label, sympy expr) for the key
    points: list[tuple[str, Any]] = field(default_factory=list)
    segments: list[tuple[int, int]] = field(default_factory=list)
    joints: list[Any] = field(default_factory=list)
    inert: set[Any] = field(default_factory=set)  # symbols of fixed bodies, loads on them

    def key(self) -> str:
        import sympy as sp

        code = cache.source_fingerprint(__name__, "closedchain.descriptor.compile")
        h = hashlib.sha256(f"{_FORMAT}/{__version__}/{code}".encode())
        for label, expr in self.ingredients:
            h.update(label.encode())
            h.update(sp.srepr(expr).encode())
        h.update(json.dumps([[n for n, _ in self.points], self.segments]).encode())
        return h.hexdigest()[:24]


# ---------------------------------------------------------------- reading the system
def _check_type(system: Any) -> Any:
    from sympy.physics import mechanics as me

    if not isinstance(system, me.System):
        raise ModelError(
            f"Mechanism.from_system needs a sympy.physics.mechanics.System, got "
            f"{type(system).__name__} (build one with System(frame, fixed_point) or "
            "System.from_newtonian(body))"
        )
    return me


def _constants(system_name: str, constants: Mapping[Any, float] | None
               ) -> dict[Any, float]:
    """The user's constants, checked: keys are symbols or names, values finite numbers."""
    import sympy as sp

    out: dict[Any, float] = {}
    for key, value in (constants or {}).items():
        if not isinstance(key, str | sp.Symbol):
            raise ModelError(f"{system_name}: constants: the key {key!r} is not a symbol or "
                             "a symbol's name")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ModelError(f"{system_name}: constants: {key} = {value!r} is not a "
                             "number") from None
        if not np.isfinite(v):
            raise ModelError(f"{system_name}: constants: {key} = {value!r} is not finite")
        out[key] = v
    return out


def _in_frame(vec: Any, frame: Any) -> Any:
    import sympy as sp

    if vec == 0:
        return sp.zeros(3, 1)
    return vec.to_matrix(frame)


def _read(system: Any, inputs: Sequence[Any], constants: Mapping[Any, float] | None,
          name: str | None, constraint_names: Sequence[str] | None) -> _Spec:
    import sympy as sp

    me = _check_type(system)
    label = name or "mechanism"
    q, u = list(system.q), list(system.u)
    problems: list[str] = []
    if not q:
        problems.append("it has no generalized coordinates (add joints or add_coordinates)")
    if len(system.u_aux):
        problems.append("auxiliary speeds (u_aux) are not supported")
    kdes = list(system.kdes)
    if len(kdes) != len(q):
        problems.append(f"it needs one kinematic differential equation per coordinate: "
                        f"{len(q)} coordinates, {len(kdes)} equations (add_kdes)")
    if len(u) != len(q):
        problems.append(f"{len(q)} coordinates but {len(u)} speeds: closedchain needs one "
                        "speed per coordinate")
    if problems:
        raise ModelError(f"{label}: " + "; ".join(problems))
    frame, origin = system.frame, system.fixed_point
    loads = list(system.loads) + [ld for act in system.actuators for ld in act.to_loads()]
    bodies = list(system.bodies)
    hol = list(system.holonomic_constraints)
    nonhol = list(system.nonholonomic_constraints)
    ins = [inputs] if isinstance(inputs, sp.Basic) else list(inputs)
    t = me.dynamicsymbols._t
    for i, sym in enumerate(ins):
        ok = isinstance(sym, sp.Symbol) or (
            isinstance(sym, sp.core.function.AppliedUndef) and sym.args == (t,))
        if not ok:
            raise ModelError(f"{label}: inputs[{i}] = {sym} is not a symbol or a dynamicsymbol")
        if sym in q or sym in u:
            raise ModelError(f"{label}: inputs[{i}] = {sym} is a coordinate or speed, not an "
                             "input")
    dup = sorted({str(s) for s in ins if ins.count(s) > 1})
    if dup:
        raise ModelError(f"{label}: inputs given twice: {dup}")
    consts = _constants(label, constants)
    n_c = len(hol) + len(nonhol)
    if constraint_names is None:
        cnames = [f"h{i + 1}" for i in range(len(hol))] + [f"nh{i + 1}" for i in
                                                          range(len(nonhol))]
    else:
        cnames = [str(c) for c in constraint_names]
        if len(cnames) != n_c or len(set(cnames)) != n_c:
            raise ModelError(f"{label}: constraint_names needs {n_c} distinct names "
                             f"({len(hol)} holonomic, then {len(nonhol)} nonholonomic), "
                             f"got {cnames}")
    spec = _Spec(label, frame, origin, q, u, kdes, hol, nonhol, ins, bodies, loads, [], [],
                 cnames, joints=list(system.joints))
    _collect(spec, me)
    _validate(spec, consts, t)
    return spec


def _collect(spec: _Spec, me: Any) -> None:
    """The expressions Kane's method consumes, in the inertial frame (the cache key)."""
    import sympy as sp

    N, origin = spec.frame, spec.origin
    ing = spec.ingredients
    ing += [("q", sp.Matrix(spec.q)), ("u", sp.Matrix(spec.u)), ("kdes", sp.Matrix(spec.kdes)),
            ("hol", sp.Matrix(spec.hol)), ("nonhol", sp.Matrix(spec.nonhol)),
            ("inputs", sp.Matrix(spec.inputs))]
    moving = []
    for b in spec.bodies:
        v = _in_frame(b.masscenter.vel(N), N)
        w = _in_frame(b.frame.ang_vel_in(N), N) if isinstance(b, me.RigidBody) else None
        if v == sp.zeros(3, 1) and (w is None or w == sp.zeros(3, 1)) and \
                sp.sympify(b.potential_energy) == 0:
            spec.inert |= sp.sympify(b.mass).free_symbols
            if w is not None:
                spec.inert |= b.central_inertia.to_matrix(N).free_symbols
            continue  # a fixed body (the ground): its mass and inertia do nothing
        moving.append(b)
        ing.append((f"body {b.name} mass", sp.sympify(b.mass)))
        ing.append((f"body {b.name} v", v))
        if w is not None:
            ing.append((f"body {b.name} w", w))
            ing.append((f"body {b.name} I", b.central_inertia.to_matrix(N)))
        ing.append((f"body {b.name} V", sp.sympify(b.potential_energy)))
    spec.bodies = moving
    acting: list[Any] = []
    for ld in spec.loads:
        k = len(acting)
        if isinstance(ld, me.Force):
            v = _in_frame(ld.point.vel(N), N)
            if v == sp.zeros(3, 1):
                spec.inert |= _in_frame(ld.force, N).free_symbols
                continue  # applied at a fixed point: does no work, enters nothing
            ing.append((f"load {k} force", _in_frame(ld.force, N)))
            ing.append((f"load {k} v", v))
            ing.append((f"load {k} r", _in_frame(ld.point.pos_from(origin), N)))
        else:
            w = _in_frame(ld.frame.ang_vel_in(N), N)
            if w == sp.zeros(3, 1):
                spec.inert |= _in_frame(ld.torque, N).free_symbols
                continue
            ing.append((f"load {k} torque", _in_frame(ld.torque, N)))
            ing.append((f"load {k} w", w))
        acting.append(ld)
    spec.loads = acting
    _drawing(spec, me)


def _drawing(spec: _Spec, me: Any) -> None:
    """Points of a stick figure: mass centres and joint points, and the links between."""
    N, origin = spec.frame, spec.origin
    names: dict[str, int] = {}

    def add(point: Any) -> int | None:
        if point.name in names:
            return names[point.name]
        try:
            r = _in_frame(point.pos_from(origin), N)
        except ValueError:
            return None
        names[point.name] = len(spec.points)
        spec.points.append((point.name, r))
        spec.ingredients.append((f"point {point.name}", r))
        return names[point.name]

    for b in spec.bodies:
        add(b.masscenter)
    for j in spec.joints:
        a, b = add(j.parent.masscenter), add(j.parent_point)
        c, d = add(j.child_point), add(j.child.masscenter)
        for p0, p1 in ((a, b), (b, c), (c, d)):
            if p0 is not None and p1 is not None and p0 != p1:
                spec.segments.append((p0, p1))


def _validate(spec: _Spec, consts: dict[Any, float], t: Any) -> None:
    """Every symbol has a value, every dynamic symbol is known, everything is smooth."""
    import sympy as sp
    from sympy.core.function import AppliedUndef

    allowed_fun = set(spec.q) | set(spec.u) | {s for s in spec.inputs
                                                if isinstance(s, AppliedUndef)}
    allowed_der = {sp.Derivative(qi, t) for qi in spec.q}
    free: set[Any] = set()
    unknown_dyn: set[Any] = set()
    explicit_t: list[str] = []
    for label, expr in spec.ingredients:
        if label in ("q", "u", "inputs"):
            continue
        expr = sp.sympify(expr)
        bad = non_smooth_part(expr)
        if bad is not None:
            raise ModelError(
                f"{spec.name}: {_describe(label)} contains the non-smooth expression {bad}: the "
                "constraint dynamics algorithm differentiates the model (use a smooth "
                "approximation, e.g. tanh(v/eps) for sign(v), sqrt(v**2 + eps**2) for Abs(v))")
        funs = expr.atoms(AppliedUndef)
        ders = expr.atoms(sp.Derivative)
        unknown_dyn |= {f for f in funs if f not in allowed_fun}
        unknown_dyn |= {d for d in ders if d not in allowed_der}
        rep = {d: sp.Dummy() for d in ders} | {f: sp.Dummy() for f in funs}
        plain = expr.xreplace(rep)
        if t in plain.free_symbols:
            explicit_t.append(_describe(label))
        free |= plain.free_symbols - {t} - set(spec.inputs)
        free -= set(rep.values())
    if unknown_dyn:
        names = sorted(str(d) for d in unknown_dyn)
        raise ModelError(f"{spec.name}: {names} are neither coordinates (system.q), speeds "
                         "(system.u) nor inputs: add them to the system or pass them in "
                         "inputs=[...]")
    if explicit_t:
        raise ModelError(f"{spec.name}: {explicit_t[0]} depends explicitly on the time t: make "
                         "that part an input (inputs=[...]) and give it as a function of t to "
                         "simulate(inputs={...})")
    values: dict[Any, float] = {}
    by_name = {k: v for k, v in consts.items() if isinstance(k, str)}
    missing = []
    for sym in sorted(free, key=str):
        if sym in consts:
            values[sym] = consts[sym]
        elif str(sym) in by_name:
            values[sym] = by_name[str(sym)]
        else:
            missing.append(sym)
    if missing:
        import difflib

        listed = ", ".join(str(s) for s in missing)
        unused = [str(k) for k in consts if k not in free and str(k) not in
                  {str(sym) for sym in free}]
        close = difflib.get_close_matches(str(missing[0]), unused, n=1)
        hint = f" (constants has '{close[0]}': a typo?)" if close else ""
        raise ModelError(f"{spec.name}: no value for the symbol{'s' if len(missing) > 1 else ''} "
                         f"{listed}: give {'them' if len(missing) > 1 else 'it'} in "
                         f"constants={{...}}{hint}")
    twice = sorted(str(sym) for sym in free if sym in consts and str(sym) in by_name)
    if twice:
        raise ModelError(f"{spec.name}: constants: {twice[0]} is given twice (as a symbol and "
                         "as a name)")
    # constants the system does not use are ignored (one dict may serve several systems);
    # a misspelt key leaves its symbol without a value, which is reported above
    spec.constants = sorted(values, key=str)
    spec.values = [values[sym] for sym in spec.constants]
    for i, h in enumerate(spec.hol):
        h = sp.sympify(h)
        if any(h.has(v) for v in spec.u) or h.atoms(sp.Derivative):
            raise ModelError(f"{spec.name}: holonomic constraint {i + 1} depends on speeds: "
                             "give it with add_nonholonomic_constraints")
    for i, g in enumerate(spec.nonhol):
        g = sp.sympify(g)
        if not (any(g.has(v) for v in spec.u) or g.atoms(sp.Derivative)):
            raise ModelError(f"{spec.name}: nonholonomic constraint {i + 1} ({g}) does not "
                             "depend on any speed: give it with add_holonomic_constraints")
    used = set()
    for label, expr in spec.ingredients:
        present = {s for s in spec.inputs if sp.sympify(expr).has(s)}
        if label.startswith("load"):
            used |= present
        elif label != "inputs" and present:
            raise ModelError(f"{spec.name}: input {sorted(map(str, present))[0]} appears in "
                             f"{_describe(label)}; inputs may appear in the loads only")
    unused = [s for s in spec.inputs if s not in used]
    if unused:
        raise ModelError(f"{spec.name}: input{'s' if len(unused) > 1 else ''} "
                         f"{', '.join(map(_name_of, unused))} "
                         f"appear{'' if len(unused) > 1 else 's'} "
                         "in no load (system.loads, actuators): add a Force or Torque with it")


def _describe(label: str) -> str:
    parts = label.split()
    if parts[0] == "body":
        what = {"mass": "the mass", "v": "the velocity", "w": "the angular velocity",
                "I": "the inertia", "V": "the potential energy"}[parts[2]]
        return f"{what} of body {parts[1]}"
    if parts[0] == "load":
        return f"load {int(parts[1]) + 1} (system.loads)"
    if parts[0] == "point":
        return f"the position of point {parts[1]}"
    return {"kdes": "the kinematic differential equations",
            "hol": "the holonomic constraints",
            "nonhol": "the nonholonomic constraints"}.get(label, label)


# ---------------------------------------------------------------- derivation
class _Converter:
    """sympy expressions of (q, u, q', inputs, constants) -> CasADi graphs."""

    def __init__(self, spec: _Spec, t: Any) -> None:
        import sympy as sp

        nq, nu, ni = len(spec.q), len(spec.u), len(spec.inputs)
        self.x = ca.SX.sym("x", nq + nu)
        self.qd = ca.SX.sym("qd", nq)
        self.ins = ca.SX.sym("inp", ni)
        self.p = ca.SX.sym("p", len(spec.constants))
        self.rep: dict[Any, Any] = {}
        syms: list[Any] = []
        for i, qi in enumerate(spec.q):
            self.rep[sp.Derivative(qi, t)] = sp.Dummy(f"qd{i}")
        for group in (spec.q, spec.u):
            for v in group:
                self.rep[v] = sp.Dummy(str(_name_of(v)))
        syms += [self.rep[v] for v in spec.q] + [self.rep[v] for v in spec.u]
        syms += [self.rep[sp.Derivative(qi, t)] for qi in spec.q]
        for k, s in enumerate(spec.inputs):
            self.rep[s] = sp.Dummy(f"in{k}")
            syms.append(self.rep[s])
        syms += list(spec.constants)
        self.syms = syms
        self.vals = ca.vertcat(self.x, self.qd, self.ins, self.p)

    def __call__(self, m: Any) -> ca.SX:
        import sympy as sp

        from closedchain.descriptor.compile import sympy_to_casadi

        m = sp.Matrix(m)
        if m.shape[0] * m.shape[1] == 0:
            return ca.SX(*m.shape)
        return sympy_to_casadi(m.xreplace(self.rep), self.syms, self.vals)


def _blocks(mass: Any) -> list[list[int]]:
    """Connected components of the sparsity graph of the (symmetric) mass matrix."""
    n = mass.shape[0]
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if mass[i, j] != 0 or mass[j, i] != 0:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values())


def _block_solve(mass: ca.SX, rhs: ca.SX, blocks: list[list[int]]) -> ca.SX:
    out = ca.SX(rhs.shape[0], rhs.shape[1])
    for rows in blocks:
        sol = (rhs[rows, :] / mass[rows[0], rows[0]] if len(rows) == 1
               else ca.solve(mass[rows, rows], rhs[rows, :]))
        for k, r in enumerate(rows):
            out[r, :] = sol[k, :]
    return out


def _potential_of_constant_loads(spec: _Spec, me: Any) -> tuple[Any, bool]:
    """``V = -sum F . r_P`` over loads that are constant in N (gravity); and whether
    every load without its inputs is such a constant force (the system is conservative)."""
    import sympy as sp

    N, origin = spec.frame, spec.origin
    zero_inputs = {s: 0 for s in spec.inputs}
    potential = sp.S.Zero
    conservative = True
    for ld in spec.loads:
        vec = ld.force if isinstance(ld, me.Force) else ld.torque
        comp = _in_frame(vec, N).xreplace(zero_inputs)
        if comp == sp.zeros(3, 1):
            continue
        if isinstance(ld, me.Force) and not me.find_dynamicsymbols(comp):
            potential -= (comp.T * _in_frame(ld.point.pos_from(origin), N))[0]
        else:
            conservative = False
    return potential, conservative


def _derive(spec: _Spec) -> str:
    """Kane's equations of the cut-open tree, closures attached; serialised (cache text)."""
    import sympy as sp
    from sympy.physics import mechanics as me

    t = me.dynamicsymbols._t
    nq, nu = len(spec.q), len(spec.u)
    km = me.KanesMethod(spec.frame, q_ind=spec.q, u_ind=spec.u, kd_eqs=spec.kdes,
                        bodies=spec.bodies, forcelist=spec.loads or None,
                        explicit_kinematics=False)
    km.kanes_equations(spec.bodies, spec.loads or None)
    mass, forcing = km.mass_matrix, km.forcing
    conv = _Converter(spec, t)
    x, p = conv.x, conv.p
    mk, fk = conv(km.mass_matrix_kin), conv(km.forcing_kin)
    kin_blocks = _blocks(km.mass_matrix_kin)
    qdot = _block_solve(mk, fk, kin_blocks)
    if ca.depends_on(qdot, conv.qd):
        raise ModelError(f"{spec.name}: the kinematic differential equations are not linear "
                         "in the coordinate rates q'")

    def sub(e: ca.SX) -> ca.SX:
        return ca.substitute(e, conv.qd, qdot)

    f_all = sub(conv(forcing))
    b_u = ca.jacobian(f_all, conv.ins) if len(spec.inputs) else ca.SX(nu, 0)
    if len(spec.inputs) and ca.depends_on(b_u, conv.ins):
        raise ModelError(f"{spec.name}: the loads are not affine in the inputs (an input "
                         "multiplies another or itself): the coupling problem needs "
                         "input-affine loads (paper eq. 17)")
    f0 = ca.substitute(f_all, conv.ins, ca.SX.zeros(conv.ins.shape[0]))
    w_mat = ca.jacobian(qdot, x[nq:])  # dq'/du
    v_bodies = sum((sp.sympify(b.potential_energy) for b in spec.bodies), sp.S.Zero)
    if v_bodies != 0:  # Kane's method ignores potential energies: add -dV/dq mapped to speeds
        v_sx = sub(conv([v_bodies]))
        f0 = f0 - ca.mtimes(w_mat.T, ca.jacobian(v_sx, x[:nq]).T)
    v_loads, conservative = _potential_of_constant_loads(spec, me)
    hol = conv(spec.hol) if spec.hol else ca.SX(0, 1)
    nonhol = sub(conv(spec.nonhol)) if spec.nonhol else ca.SX(0, 1)
    g_h = ca.jacobian(ca.mtimes(ca.jacobian(hol, x[:nq]), qdot), x[nq:]) if spec.hol \
        else ca.SX(0, nu)
    g_nh = ca.jacobian(nonhol, x[nq:]) if spec.nonhol else ca.SX(0, nu)
    gmat = ca.vertcat(g_h, g_nh)
    m_sx = sub(conv(mass))
    blocks = _blocks(mass)
    m_c = gmat.shape[0]
    rhs = ca.horzcat(f0, gmat.T, b_u)
    sol = _block_solve(m_sx, rhs, blocks)
    a = ca.vertcat(qdot, sol[:, 0])
    a12 = ca.vertcat(ca.SX(nq, m_c), sol[:, 1 : 1 + m_c])
    b1 = ca.vertcat(ca.SX(nq, len(spec.inputs)), sol[:, 1 + m_c :])
    c = ca.vertcat(hol, nonhol)
    kinetic = sum((sp.sympify(b.kinetic_energy(spec.frame)) for b in spec.bodies), sp.S.Zero)
    t_sx = sub(conv([kinetic]))
    v_sx = sub(conv([v_loads + v_bodies]))
    points = (ca.vertcat(*[sub(conv(r)) for _, r in spec.points]) if spec.points
              else ca.SX(0, 1))
    outs = [a, a12, b1, c, qdot, t_sx, v_sx, points, m_sx, f0, gmat, b_u]
    names = ["a", "A12", "B1", "c", "qdot", "T", "V", "points", "M", "f", "G", "B_u"]
    fun = ca.Function("mechanism", [x, p], outs, ["x", "p"], names, {"cse": True})
    meta = {"conservative": conservative, "mass_blocks": blocks,
            "n_constraints": m_c}
    return json.dumps({"meta": meta, "function": fun.serialize()})


# ---------------------------------------------------------------- assembly
def _load(spec: _Spec) -> tuple[ca.Function, dict[str, Any], bool]:
    key = spec.key()
    text, hit = cache.cached_text("mech", key, lambda: _derive(spec))
    try:
        doc = json.loads(text)
        return ca.Function.deserialize(doc["function"]), doc["meta"], hit
    except (ValueError, KeyError, RuntimeError):  # a damaged entry: derive again
        text = _derive(spec)
        cache.store_text("mech", key, text)
        doc = json.loads(text)
        return ca.Function.deserialize(doc["function"]), doc["meta"], False


def mechanism_from_system(
    system: Any,
    inputs: Sequence[Any] = (),
    constants: Mapping[Any, float] | None = None,
    *,
    name: str | None = None,
    constraint_names: Sequence[str] | None = None,
) -> Mechanism:
    """The mechanism of a :class:`sympy.physics.mechanics.System` (see the module text).

    A body's ``potential_energy`` (which sympy's ``LagrangesMethod`` uses and its
    ``KanesMethod`` ignores) enters as the generalized force ``-dV/dq`` mapped to
    the speeds, as in Lagrange's equations.

    Declared outputs: ``kinetic_energy``, ``potential_energy`` (of the constant
    forces such as gravity, and of the bodies' ``potential_energy``),
    ``energy`` (their sum; ``conservative`` says whether it is conserved when
    the inputs are zero), ``points`` (the stick figure's points, 3 per point),
    ``mass_matrix``, ``forcing``, ``constraint_jacobian`` (``G``, in the speeds)
    and ``input_matrix`` (``B_u``).
    """
    t0 = time.perf_counter()
    spec = _read(system, inputs, constants, name, constraint_names)
    fun, meta, hit = _load(spec)
    nq, nu = len(spec.q), len(spec.u)
    x = ca.SX.sym("x", nq + nu)
    p = ca.SX.sym("p", len(spec.constants))
    out = dict(zip(fun.name_out(), fun(x, p), strict=True))
    cnames = tuple(spec.constraint_names)
    levels = (POSITION,) * len(spec.hol) + (VELOCITY,) * len(spec.nonhol)
    qn = tuple(_name_of(v) for v in spec.q)
    un = tuple(_name_of(v) for v in spec.u)
    inn = tuple(_name_of(v) for v in spec.inputs)
    s = InputAffineSystem(
        x=x, a=out["a"], B=ca.horzcat(out["A12"], out["B1"]), c=out["c"],
        n_fictitious=len(cnames), p=p, p_value=np.array(spec.values, float),
        state_names=qn + un, fictitious_names=tuple(f"lambda_{c}" for c in cnames),
        input_names=inn, output_names=cnames, n_coordinates=nq, name=spec.name,
    )
    _check_mass_matrix(spec, x, p, out["M"])
    if spec.hol and spec.nonhol:
        _check_repeated_closures(spec, x, p, out["G"])
    qdot = out["qdot"]
    declared = {"kinetic_energy": out["T"], "potential_energy": out["V"],
                "energy": out["T"] + out["V"], "points": out["points"],
                "mass_matrix": out["M"], "forcing": out["f"],
                "constraint_jacobian": out["G"], "input_matrix": out["B_u"]}
    t = me_t()

    def table() -> SymbolTable:
        import sympy as sp

        vals: dict[Any, Any] = {}
        for i, v in enumerate(spec.q):
            vals[v] = x[i]
            vals[sp.Derivative(v, t)] = qdot[i]
        for i, v in enumerate(spec.u):
            vals[v] = x[nq + i]
        for j, c in enumerate(spec.constants):
            vals[c] = p[j]
        return SymbolTable(vals, tuple(spec.inputs))

    return Mechanism(
        system=s, coordinates=qn, speeds=un, constraints=cnames, inputs=inn,
        constraint_levels=levels, declared_outputs=declared,
        conservative=bool(meta["conservative"]), name=spec.name,
        build_time_s=time.perf_counter() - t0, cache_hit=hit,
        parameters={str(c): v for c, v in zip(spec.constants, spec.values, strict=True)},
        qdot=qdot, symbol_table=table,
        drawing={"points": tuple(n for n, _ in spec.points),
                 "segments": tuple(spec.segments)},
        producer={"kind": "sympy.physics.mechanics.System", "system": system,
                  "mass_blocks": meta["mass_blocks"]},
    )


def _random_states(spec: _Spec, n: int, k: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.uniform(-1.3, 1.3, n) for _ in range(k)]


def _check_mass_matrix(spec: _Spec, x: ca.SX, p: ca.SX, mass: ca.SX) -> None:
    """The tree's mass matrix must be regular (paper eq. 11 solves with it)."""
    f = ca.Function("m", [x, p], [mass])
    values = np.array(spec.values, float)
    nulls = []
    for xv in _random_states(spec, x.numel()):
        m = np.array(f(xv, values))
        if not np.all(np.isfinite(m)):
            return
        w, v = np.linalg.eigh(0.5 * (m + m.T))
        small = w <= 1e-12 * max(abs(w[-1]), 1e-300) if w[-1] != 0 else np.ones(w.size, bool)
        if not small.any():
            return
        nulls.append(np.linalg.norm(v[:, small], axis=1))
    speeds = [_name_of(spec.u[i]) for i in np.flatnonzero(np.max(nulls, axis=0) > 0.1)]
    raise ModelError(
        f"{spec.name}: the mass matrix of the cut-open tree is singular (the speeds "
        f"{', '.join(speeds)} move no mass): closedchain solves with it (paper eq. 11), so "
        "every body needs mass and inertia; give a massless link a small mass, or model a "
        "massless two-force link as a distance closure between its end points")


def _check_repeated_closures(spec: _Spec, x: ca.SX, p: ca.SX, g: ca.SX) -> None:
    """Refuse velocity-level closures that repeat the time derivative of holonomic ones.

    ``System.velocity_constraints`` of sympy holds the holonomic closures' time
    derivatives; a user may also have added them as nonholonomic constraints.  Then the
    rows of ``G`` are dependent at *every* state (a redundant closure is dependent only
    on N): tested at random states.
    """
    f = ca.Function("g", [x, p], [g])
    nh, nn = len(spec.hol), len(spec.nonhol)
    deficient = []
    for xv in _random_states(spec, x.numel()):
        try:
            gv = np.array(f(xv, np.array(spec.values, float)))
        except RuntimeError:
            return
        if not np.all(np.isfinite(gv)):
            return
        full = np.linalg.matrix_rank(gv, tol=1e-10 * max(np.abs(gv).max(), 1e-300))
        deficient.append(full < np.linalg.matrix_rank(gv[:nh]) + nn)
    if all(deficient):
        raise ModelError(
            f"{spec.name}: the nonholonomic constraints repeat time derivatives of the "
            "holonomic ones (their rows of the Jacobian are dependent at every state): give "
            "each closure once, as add_holonomic_constraints; closedchain takes its derivative "
            "itself (sympy's velocity_constraints do the same)")


def me_t() -> Any:
    """sympy.physics.mechanics' time symbol."""
    from sympy.physics import mechanics as me

    return me.dynamicsymbols._t
