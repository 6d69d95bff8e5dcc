"""Launching a robot's nodes from a launch file (docs/launch.md)."""

from .launcher import launch
from .spec import LaunchSpec, ProcessSpec, Restart, Role, load_launch

__all__ = ["LaunchSpec", "ProcessSpec", "Restart", "Role", "launch", "load_launch"]
