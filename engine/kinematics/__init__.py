"""Kinematics: the 24 topologies, mechanisms and their files, the simulator (generic and generated kernels)."""
