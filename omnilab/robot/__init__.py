"""The robot: kinematics of the three-wheel omnidirectional base (and, later, its driver)."""
