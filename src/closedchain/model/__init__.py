"""The robot's model: one arm per subsystem (Lagrange), assembly, kinematics."""
