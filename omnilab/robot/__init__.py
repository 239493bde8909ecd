"""The robot: the omni base's kinematics, its serial protocol and driver, an emulated controller,
camera sources, bench checks and the run loop on the robot (see docs/robot.md)."""
