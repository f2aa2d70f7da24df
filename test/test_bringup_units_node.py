"""
``gear-ros bringup --rerun ... --units | --face-width-mm MM`` hands the units to the bridge.

No process is started: the bring-up's own command lines (:meth:`gear_ros.bringup.Bringup.commands`,
what :meth:`~gear_ros.bringup.Bringup.start` runs) are read back through the bridge's own option
parser (:func:`gear_ros.nodes.rerun_bridge.parse_options`, which needs rclpy: hence ``_node``),
so the test fails if either side stops understanding the other. Bad values are one line, exit
code 2, nothing started and no file made.
"""
import argparse

from gear_ros import bringup as bringup_mod
from gear_ros.cli import bringup, main
from gear_ros.core.units import GearUnits
from gear_ros.nodes import rerun_bridge
import pytest


def commands(*argv):
    parser = argparse.ArgumentParser()
    bringup.add_arguments(parser)
    args = parser.parse_args(list(argv))
    return bringup.make_bringup(args, bringup.check(args)).commands()


def bridge_options(cmd):
    """Parse a bridge command line as the bridge does (``cmd``: ``[python, -c, code, ...]``)."""
    assert cmd[1] == '-c' and 'runtime.rerun_bridge()' in cmd[2]
    return rerun_bridge.parse_options(['rerun_bridge', *cmd[3:]])


@pytest.mark.parametrize('extra, face_width', [
    (['--units'], 20.0),                          # the default gear: 20 mm, steel
    (['--face-width-mm', '35'], 35.0),            # implies --units
    (['--units', '--face-width-mm', '12.5'], 12.5),
])
def test_the_bridge_gets_the_units_asked_for(tmp_path, extra, face_width):
    rrd = tmp_path / 'run.rrd'
    cmds = commands('--rerun', str(rrd), '--scenario', 'optimal', *extra)
    assert list(cmds) == ['rerun_bridge', 'controller', 'plant']
    opts = bridge_options(cmds['rerun_bridge'])
    assert opts.save == str(rrd)
    assert opts.units == GearUnits.from_gear(face_width=face_width * 1e-3)
    assert opts.plant is not None           # the scenario still reaches the bridge
    # The units are the bridge's business only.
    for name in ('controller', 'plant'):
        assert not {'--units', '--face-width-mm'} & set(cmds[name])


def test_without_units_the_bridge_logs_dimensionless_only(tmp_path):
    cmds = commands('--rerun', str(tmp_path / 'run.rrd'))
    assert bridge_options(cmds['rerun_bridge']).units is None
    assert '--units' not in cmds['rerun_bridge']


def test_a_face_width_reaches_the_bridge_exactly():
    # Bringup used directly: the float goes through the command line unchanged.
    width = 0.1 + 0.2                              # not a short decimal
    loop = bringup_mod.Bringup('baseline', rerun='x.rrd', face_width_mm=width, loop_cpus=None)
    opts = bridge_options(loop.commands()['rerun_bridge'])
    assert opts.units == GearUnits.from_gear(face_width=width * 1e-3)


@pytest.mark.parametrize('extra, message', [
    (['--face-width-mm', '-3'], '--face-width-mm -3: face_width=-0.003 is outside'),
    (['--face-width-mm', 'nan'], '--face-width-mm nan: face_width must be finite'),
    (['--face-width-mm', '0'], '--face-width-mm 0: face_width=0.0 is outside'),
    (['--face-width-mm', '2e5'], 'face_width=200.0 is outside'),
])
def test_bad_units_are_one_line_and_start_nothing(tmp_path, monkeypatch, capsys, extra,
                                                  message):
    monkeypatch.setattr(bringup_mod.Bringup, 'start', lambda self: pytest.fail('started'))
    rrd = tmp_path / 'run.rrd'
    with pytest.raises(SystemExit) as exc:
        main(['bringup', '--rerun', str(rrd), *extra])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('gear-ros bringup: error: '), lines
    assert message in lines[0]
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match='--face-width-mm'):
        bringup_mod.Bringup('baseline', rerun=rrd, face_width_mm=float(extra[1]))


@pytest.mark.parametrize('extra', [['--units'], ['--face-width-mm', '20']])
def test_units_without_the_bridge_are_refused(tmp_path, monkeypatch, capsys, extra):
    monkeypatch.setattr(bringup_mod.Bringup, 'start', lambda self: pytest.fail('started'))
    with pytest.raises(SystemExit) as exc:
        main(['bringup', '--record', str(tmp_path / 'run.mcap'), *extra])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        'gear-ros bringup: error: --units and --face-width-mm apply to the Rerun bridge: add '
        '--rerun FILE.rrd']
    assert not list(tmp_path.iterdir())
