"""Simulation: scenarios, reference paths and time laws, the integration driver."""
