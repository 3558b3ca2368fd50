"""Error hierarchy of closedchain.

Every error a user can cause derives from :class:`ClosedChainError`; the CLI
turns these into one line on stderr and a non-zero exit code, never a
traceback.  Each subclasses a builtin so that library users can catch the
usual ``ValueError`` / ``RuntimeError`` as well.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np


class ClosedChainError(Exception):
    """Base class of all errors closedchain raises on purpose."""


class ParameterError(ClosedChainError, ValueError):
    """An invalid parameter file or parameter value (names file and key)."""


class ScenarioError(ClosedChainError, ValueError):
    """An invalid scenario file or scenario value (names file and key)."""


class SettingsError(ScenarioError):
    """Bad run settings (poles, integrator settings, the start state) given to the library
    or the CLI; the message uses the caller's words (``rtol=`` or ``--rtol``)."""


class ModelError(ClosedChainError, ValueError):
    """A model that cannot be built or used as asked (e.g. an unreachable point)."""


class StartStateError(SettingsError, ModelError):
    """A start state that does not fit the mechanism (its length, names, values): a run
    setting, and a mistake about the mechanism, so both kinds of handler catch it."""


class KinematicsError(ModelError):
    """A point outside the workspace or a singular configuration.

    Raised by :meth:`Reference.check_workspace`, it carries the attributes declared
    here (the arm, 1-based, the arc length ``s``, the segment, 1-based, the point and
    its reach margin); other raisers set none of them.
    """

    arm: int
    s: float
    segment: int
    point: np.ndarray
    reach_margin: float


class RankConditionError(ClosedChainError, ValueError):
    """A rank assumption of the constraint dynamics algorithm (paper §3.2) fails.

    Carries the step ``k``, which rank (``what``), the rank found and expected
    and the point ``x`` where it failed.
    """

    def __init__(
        self,
        message: str,
        *,
        step: int | None = None,
        what: str = "",
        rank: int | None = None,
        expected: int | None = None,
        point: Any = None,
    ) -> None:
        super().__init__(message)
        self.step = step
        self.what = what
        self.rank = rank
        self.expected = expected
        self.point = point


class SimulationError(ClosedChainError, RuntimeError):
    """A simulation that had to stop (names the time in the run)."""

    def __init__(self, message: str, *, t: float | None = None, partial: Any = None) -> None:
        super().__init__(message)
        self.t = t
        self.partial = partial


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM reached the process (``signal`` names it)."""

    def __init__(self, signal: str = "SIGINT") -> None:
        super().__init__(signal)
        self.signal = signal


class InterruptedRun(SimulationError):
    """A run stopped by SIGINT or SIGTERM; ``partial`` holds the samples integrated so far."""

    def __init__(self, signal: str, t: float, partial: Any = None) -> None:
        super().__init__(f"interrupted by {signal} at t = {t:.6g} s", t=t, partial=partial)
        self.signal = signal
