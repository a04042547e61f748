"""Simulation: worlds, kinematics, rendering. Import from the submodules."""
