"""
The closed loop without ROS: what the plant and controller nodes and the offline runs share.

:class:`PlantLoop` (step schedule, commands, stall pauses, divergence, diagnostics) and
:class:`ControllerLoop` (delay line, lookahead, force commands) talk to the world through
callbacks and a clock (:class:`WallClock`, or :class:`FakeClock` in tests), so every loop
behaviour runs deterministically without DDS; :mod:`gear_ros.loop.inprocess` connects the two
through a simulated link for offline runs and tests.
"""
from gear_ros.loop.clock import FakeClock, WallClock
from gear_ros.loop.commands import CommandQueue
from gear_ros.loop.controller_loop import ControllerLoop
from gear_ros.loop.plant_loop import PlantLoop

__all__ = ['CommandQueue', 'ControllerLoop', 'FakeClock', 'PlantLoop', 'WallClock']
