"""Coupling feedback (paper §3.1-3.4) and control on N (§3.5)."""

from closedchain.feedback.coupling import CouplingFeedback, coupling_feedback

__all__ = ["CouplingFeedback", "coupling_feedback"]
