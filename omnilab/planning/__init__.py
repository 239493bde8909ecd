"""Planners: the classic DWA (Fox 1997), the APF (Khatib 1986), the paper's IDWA and SPA."""

from omnilab.planning.base import STOP, Command, Planner, PlanResult, VelocityLimits, limit_command

__all__ = ("STOP", "Command", "PlanResult", "Planner", "VelocityLimits", "limit_command")
