"""
Rerun bridge node: live gear topics and parameter changes -> :class:`RerunSink`.

``ros2 run gear_ros rerun_bridge [--save FILE.rrd | --connect URL | --spawn] [--units]
[--face-width-mm MM] [--ros-args ...]`` (default ``--save out/gear.rrd``). The file is complete
on Ctrl-C, SIGTERM and SIGHUP. It shows the true state beside the measured one and the
commanded force beside the applied one (the state's ``gear_mesh/measured`` and
``gear_mesh/actuator`` joints); ``--units`` adds every series in um, mm/s and N and a
``physical_time`` timeline (:mod:`gear_ros.io.rerun_sink`).

Memory stays flat however long it runs: the sink keeps one batch and a few forcing periods
(:class:`gear_ros.io.rerun_sink.RerunSink`), and the ``.rrd`` is written without Rerun's footer,
whose chunk manifest the file sink holds in memory until the end (it grew the bridge 12 MB per
minute, 344 to 456 MB in 9 minutes; ``bench/bench_soak.py`` measures it). The file is still a
valid stream for the viewer and ``rerun.dataframe``; ``--footer`` writes the footer (for
``rerun rrd verify`` or random access) at a cost of about 1.4 kB per chunk, some 10 MB per
minute live; ``rerun rrd optimize`` adds one afterwards. Rerun warns once at start that the
file has no footer.

The controller's ``/diagnostics`` (status ``gear_controller: feedback``) place its setting on
the equilibrium's stability chart (``--stability-plane``, default ``g1,tau_d_T``; see
:meth:`gear_ros.io.rerun_sink.RerunSink.set_operating_point`).

Spun like the plant and the controller: rclpy's ``EventsExecutor`` from the main thread
(``GEAR_ROS_EXECUTOR=single``: the default executor), start-up objects frozen out of the garbage
collector (``gc.freeze``), and SIGINT/SIGTERM only set a flag: with rclpy's own handlers a
Ctrl-C during a flood sometimes ended in a pybind11 ``RuntimeError`` from ``take_message``
(a traceback and exit code 1; 1 in 8 tries here, 0 in 12 since).
"""
import argparse
from pathlib import Path
import sys
import time

from gear_ros import topics
from gear_ros.io.rerun_sink import (close_recording, open_recording, parameter_event_values,
                                    parse_stability_plane, RerunSink)
from gear_ros.nodes import conversions
from gear_ros.nodes import runtime
from gear_ros.nodes.qos import DIAGNOSTICS_QOS, GEAR_QOS
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events, QoSHistoryPolicy, QoSProfile
from rclpy.utilities import remove_ros_args

DEFAULT_SAVE = 'out/gear.rrd'
# GEAR_QOS with a deep reader queue: the bridge only watches, and a short stall (a flush, the
# GIL) must not cost samples (depth 10 lost ~9% of a lockstep run here).
BRIDGE_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=2000,
                        reliability=GEAR_QOS.reliability, durability=GEAR_QOS.durability)


class RerunBridgeNode(Node):
    """Subscribe to the gear state, the commanded force and ``/parameter_events``."""

    def __init__(self, rec, plant=None, ctrl=None, flush_interval_s=0.05, batch_size=500,
                 phase_interval_s=0.2, units=None, stability_plane=('g1', 'tau_d_T'),
                 **kwargs):
        super().__init__('gear_rerun_bridge', **kwargs)
        self._sink = RerunSink(rec, plant, ctrl, flush_interval_s=flush_interval_s,
                               batch_size=batch_size, phase_interval_s=phase_interval_s,
                               phase_max_per_batch=1, phase_points=1000, units=units,
                               stability_plane=stability_plane)
        self.dropped = 0                     # messages without a finite x, x' (or u)
        self._state_sub = self.create_subscription(
            conversions.STATE_MSG, topics.STATE, self._on_state, BRIDGE_QOS)
        self._force_sub = self.create_subscription(
            conversions.FORCE_MSG, topics.FEEDBACK_FORCE, self._on_force, BRIDGE_QOS)
        self._param_sub = self.create_subscription(
            ParameterEvent, topics.PARAMETER_EVENTS, self._on_parameters,
            qos_profile_parameter_events)
        self._diag_sub = self.create_subscription(
            conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS, self._on_diagnostics,
            DIAGNOSTICS_QOS)
        self._timer = self.create_timer(flush_interval_s, self._sink.flush_if_due)
        self._closed = False

    @property
    def sink(self):
        """Return the :class:`RerunSink` fed by this node."""
        return self._sink

    def _on_state(self, msg):
        state = conversions.state_from_msg(msg)
        if state is None:
            self.dropped += 1
            return
        xm, vm, ua = conversions.chain_values_from_msg(msg)
        self._sink.add_sample(*state, time.time_ns(), xm=xm, vm=vm, u_applied=ua)

    def _on_force(self, msg):
        force = conversions.force_from_msg(msg)
        if force is None:
            self.dropped += 1
            return
        self._sink.add_force(*force, time.time_ns())

    def _on_diagnostics(self, msg):
        self._sink.add_diagnostics(msg)

    def _on_parameters(self, msg):
        node, values = parameter_event_values(msg)
        if node != self.get_fully_qualified_name() and values:
            self._sink.update_params(values, source=node)

    def close(self):
        """Log everything still buffered (the recording itself belongs to the caller)."""
        if not self._closed:
            self._closed = True
            self._sink.flush()

    def destroy_node(self):
        """Flush the sink, then destroy the node."""
        self.close()
        super().destroy_node()


def build_parser():
    """Return the parser for the options before ``--ros-args``."""
    parser = argparse.ArgumentParser(
        prog='rerun_bridge', description='Show the live gear run in Rerun.')
    parser.add_argument('--save', metavar='FILE.rrd',
                        help=f'write an .rrd file (default {DEFAULT_SAVE} if no other sink)')
    parser.add_argument('--connect', metavar='URL',
                        help='stream to a viewer, e.g. rerun+http://127.0.0.1:9876/proxy')
    parser.add_argument('--spawn', action='store_true', help='start a native viewer')
    parser.add_argument('--footer', action='store_true',
                        help='end the .rrd with a chunk manifest (kept in memory until the end: '
                             'about 10 MB per minute live; default off, memory stays flat)')
    parser.add_argument('--units', action='store_true',
                        help='also log every series in physical units (um, mm/s, N) from the '
                             "study's gear data (20 mm face width, steel)")
    parser.add_argument('--face-width-mm', type=float, metavar='MM',
                        help='face width for the physical scales (implies --units)')
    parser.add_argument('--scenario', help='initial parameters until /parameter_events say '
                        'otherwise (name or YAML file; default: the study baseline)')
    parser.add_argument('--stability-plane', default='g1,tau_d_T', metavar='X,Y',
                        help='plane of the stability chart: two of g1, g2, tau_d_T, tau_v_T '
                             '(default g1,tau_d_T)')
    return parser


def parse_options(argv):
    """
    Return the bridge's options from ``argv`` (``sys.argv`` form, ROS arguments allowed).

    Adds ``plane`` (the two names), ``plant``/``ctrl`` (from ``--scenario``, or None) and
    ``units`` (a ``GearUnits`` or None), resolves the default ``--save`` and makes its
    directory; a bad value ends in ``parser.error`` (usage and the reason, ``SystemExit(2)``)
    with no recording opened.
    """
    parser = build_parser()
    opts = parser.parse_args(remove_ros_args(list(argv))[1:])
    if not (opts.save or opts.connect or opts.spawn):
        opts.save = DEFAULT_SAVE
    if opts.save:
        if Path(opts.save).suffix != '.rrd':
            parser.error(f'--save {opts.save}: the file name must end in .rrd')
        try:
            Path(opts.save).parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f'--save {opts.save}: cannot create its directory: '
                         f'{exc.strerror or exc}')
    try:
        opts.plane = parse_stability_plane(opts.stability_plane)
    except ValueError as exc:
        parser.error(str(exc))
    opts.plant = opts.ctrl = None
    if opts.scenario:
        from gear_ros.core import load_scenario
        try:
            opts.plant, opts.ctrl = load_scenario(opts.scenario)
        except (ValueError, OSError) as exc:
            parser.error(f'--scenario {opts.scenario}: {exc}')
    from gear_ros.core.units import GearUnits
    try:
        opts.units = GearUnits.from_options(opts.units, opts.face_width_mm)
    except ValueError as exc:
        parser.error(str(exc))
    return opts


def main(args=None):
    """Run the bridge until Ctrl-C or SIGTERM, then close the recording."""
    argv = list(sys.argv if args is None else args)
    opts = parse_options(argv)
    units = opts.units
    try:
        rec = open_recording(save=opts.save, connect=opts.connect, spawn=opts.spawn,
                             footer=opts.footer, physical=units is not None)
    except ValueError as exc:
        build_parser().error(str(exc))
    return runtime.run(lambda context: RerunBridgeNode(rec, opts.plant, opts.ctrl, units=units,
                                                       stability_plane=opts.plane,
                                                       context=context), argv,
                       'rerun_bridge', on_exit=lambda node: close_recording(rec))


if __name__ == '__main__':
    sys.exit(main())
