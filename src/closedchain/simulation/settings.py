"""The integrator settings and their defaults (no numerical imports: the CLI's parser
reads them, and ``closedchain --help`` stays fast)."""

from __future__ import annotations

#: the compiled methods (SUNDIALS CVODES on the compiled closed loop)
COMPILED_METHODS = ("CVODES", "CVODES-BDF")
#: the compiled CVODES methods, then scipy's solve_ivp methods
METHODS = (*COMPILED_METHODS, "RK45", "DOP853", "Radau", "BDF", "LSODA")
#: the methods that use the Jacobian d rhs / dx
IMPLICIT_METHODS = ("CVODES-BDF", "Radau", "BDF", "LSODA")
DEFAULT_METHOD = "CVODES"
#: default tolerances of solve_ivp's methods: DOP853 at rtol 1e-9 / atol 1e-11 keeps the
#: coupling errors on their analytic decay law to ~1e-8 relative and the residual at
#: ~1e-13 m (robot.md)
DEFAULT_RTOL = 1e-9
DEFAULT_ATOL = 1e-11
#: default tolerances of the CVODES methods: Adams' error at a given tolerance is about
#: 1e4 times DOP853's (benchmarks/README.md), so two decades tighter give the same
#: accuracy (S1: TCP 2e-12 m, residual 3e-12 m), at no extra cost in evaluations
COMPILED_RTOL = 1e-12
COMPILED_ATOL = 1e-14
DEFAULT_DT = 1e-3
DEFAULT_COUPLING_POLES = (-25.0, -25.0)
#: most output samples a run may write (10 million rows is about 3 GB of CSV)
MAX_SAMPLES = 10_000_000
#: most right-hand-side evaluations a run may use before it stops (stiff or
#: diverging dynamics; about a minute of integration at 10 us each)
MAX_RHS_EVALUATIONS = 5_000_000
#: a start is consistent when every restriction (c, c', ...) is below this
CONSISTENT_TOL = 1e-10
#: the residuals count as settled after this many time constants of the
#: slowest coupling pole (0.5 s at -25: robot.md's "after the first 0.5 s")
SETTLE_TIME_CONSTANTS = 12.5


