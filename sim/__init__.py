"""Cloth simulation (NVIDIA Warp mass-spring model), the expert database, fitting and discovery."""
