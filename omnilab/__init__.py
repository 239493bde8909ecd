"""omnilab: obstacle avoidance for an omnidirectional robot with a hyperbolic-mirror camera.

Implements Li et al., "Obstacle Avoidance of Mobile Robot Based on HyperOmni Vision" (2019).
SI units inside the package (m, s, rad); robot frame x forward, y left, angles CCW positive.
"""

__version__ = "0.1.0"
