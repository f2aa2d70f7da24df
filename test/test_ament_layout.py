"""The pip-only ament layout (``python -m gear_ros.ament_layout``) as ROS tools read it."""
import os
from pathlib import Path

from gear_ros import ament_layout

REPO = Path(__file__).resolve().parents[1]


def walked(share):
    """Return the files ``os.walk`` sees under ``share`` (ros2launch and ament walk like this)."""
    return {str(Path(root, name).relative_to(share))
            for root, _, names in os.walk(share) for name in names}


def test_share_holds_real_directories_of_file_links(tmp_path):
    ament_layout.install(tmp_path)
    share = tmp_path / 'share' / 'gear_ros'
    assert (tmp_path / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'gear_ros').is_file()
    for folder in ('config', 'launch'):
        assert (share / folder).is_dir() and not (share / folder).is_symlink()
    expected = {'package.xml', 'launch/gear_sim_launch.py'} | {
        f'config/{p.name}' for pattern in ('*.yaml', '*.xml')
        for p in (REPO / 'config').glob(pattern)}
    assert walked(share) == expected
    for rel in expected:
        assert (share / rel).resolve() == (REPO / rel).resolve()
    for exe in ('plant', 'controller', 'recorder', 'replayer', 'rerun_bridge'):
        assert os.access(tmp_path / 'lib' / 'gear_ros' / exe, os.X_OK)


def test_a_directory_link_of_earlier_versions_is_replaced(tmp_path):
    share = tmp_path / 'share' / 'gear_ros'
    share.mkdir(parents=True)
    (share / 'launch').symlink_to(REPO / 'launch')
    (share / 'config').mkdir()
    (share / 'config' / 'gone.yaml').symlink_to(tmp_path / 'missing.yaml')
    ament_layout.install(tmp_path)
    assert not (share / 'launch').is_symlink()
    assert 'launch/gear_sim_launch.py' in walked(share)
    assert not (share / 'config' / 'gone.yaml').is_symlink()
    assert ament_layout.install(tmp_path) == []          # the second run changes nothing


def test_an_existing_ros2_is_never_overwritten(tmp_path, monkeypatch):
    monkeypatch.setenv('PATH', str(tmp_path / 'bin'))
    ros2 = tmp_path / 'bin' / 'ros2'
    ros2.parent.mkdir()
    ros2.write_text('#!/bin/sh\n# the real ros2cli\n')
    ros2.chmod(0o755)
    ament_layout.install(tmp_path)
    assert ros2.read_text() == '#!/bin/sh\n# the real ros2cli\n'


def test_ros2_is_installed_where_there_is_none(tmp_path, monkeypatch):
    monkeypatch.setenv('PATH', str(tmp_path / 'empty'))
    ament_layout.install(tmp_path)
    assert 'from gear_ros.ros2cli import main' in (tmp_path / 'bin' / 'ros2').read_text()


def test_compile_warms_the_node_kernels(capsys):
    assert ament_layout.main(['--compile']) == 0
    assert 'numba kernels of plant and controller compiled or loaded' in capsys.readouterr().out
    assert ament_layout.main(['--bogus']) == 2
