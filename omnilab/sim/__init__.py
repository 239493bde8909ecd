"""Simulation: the challenge field and layouts, the pymunk world, the synthetic omni camera."""
