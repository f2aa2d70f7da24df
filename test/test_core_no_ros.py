"""The numerics core imports and runs without ROS."""
import subprocess
import sys


def _run(code):
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=300)


def test_core_imports_with_rclpy_blocked():
    # sys.modules['rclpy'] = None makes any `import rclpy` raise ImportError.
    res = _run("import sys; sys.modules['rclpy'] = None; import gear_ros.core")
    assert res.returncode == 0, res.stderr


def test_core_does_not_import_rclpy_or_messages():
    res = _run(
        'import sys\n'
        'import gear_ros.core as core\n'
        'plant, ctrl = core.load_scenario("baseline")\n'
        'assert core.solve(plant, ctrl, periods=1).success\n'
        'bad = sorted(m for m in sys.modules if m.split(".")[0] in '
        '{"rclpy", "rcl_interfaces", "std_msgs", "builtin_interfaces", "rosidl_parser"}'
        ' or m.endswith(".msg"))\n'
        'print(",".join(bad))\n')
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == ''
