"""The arm_view node's parameters, each declared once (see core.declarations)."""
from __future__ import annotations

from dataclasses import dataclass

from trajectory_ik.core.declarations import setting


@dataclass
class ArmViewOptions:
    """Where the 3-D view is served, and how often it re-poses the robot."""

    port: int = setting(
        8080, 'TCP port of the web page (and its websocket)', read_only=True, low=1,
        high=65535)
    host: str = setting(
        '127.0.0.1', 'address to serve on: 127.0.0.1 is this machine only, 0.0.0.0 every '
        'network it is on', read_only=True)
    display_rate: float = setting(
        30.0, 'how often the robot is re-posed in the view while a browser is connected [Hz]',
        read_only=True, low=1.0, high=120.0)
