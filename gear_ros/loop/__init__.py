"""
The closed loop without ROS: what the plant and controller nodes and the offline runs share.

:class:`PlantLoop` (step schedule, commands, stall pauses, divergence, diagnostics) and
:class:`ControllerLoop` (delay line, lookahead, force commands) talk to the world through
callbacks and a clock (:class:`WallClock`, or :class:`FakeClock` in tests), so every loop
behaviour runs deterministically without DDS; :mod:`gear_ros.loop.inprocess` connects the two
through a simulated link for offline runs and tests. Between the plant's state and the
controller, and between the command and the applied force, sit the sensor, actuator and load
chains (:mod:`gear_ros.loop.sensor`, :mod:`~gear_ros.loop.actuator`, :mod:`~gear_ros.loop.load`,
keyed random draws from :mod:`~gear_ros.loop.rng`); :func:`gear_ros.loop.offline.solve_loop` is
the compiled offline loop with them, equal to the per-step :class:`~gear_ros.loop.offline.
PlantChains` that the plant node runs.
"""
from gear_ros.loop.clock import FakeClock, WallClock
from gear_ros.loop.commands import CommandQueue
from gear_ros.loop.controller_loop import ControllerLoop
from gear_ros.loop.plant_loop import PlantLoop

__all__ = ['CommandQueue', 'ControllerLoop', 'FakeClock', 'PlantLoop', 'WallClock']
