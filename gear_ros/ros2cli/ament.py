"""
The ament resource index as ``ros2 run`` and ``ros2 pkg`` read it (no rclpy).

A prefix is an install root (``AMENT_PREFIX_PATH`` entries, first wins). A pip-only venv does
not set ``AMENT_PREFIX_PATH``, so ``sys.prefix`` is searched last as a fallback: that is where
the ROS wheels and :mod:`gear_ros.ament_layout` put ``share/ament_index`` and ``lib/<pkg>``.
"""
import os
from pathlib import Path
import sys

PACKAGES = Path('share', 'ament_index', 'resource_index', 'packages')


class PackageNotFound(Exception):
    """No prefix has an ament index marker for the package."""


class MultipleExecutables(Exception):
    """More than one executable file matches the requested name."""

    def __init__(self, paths):
        super().__init__(paths)
        self.paths = list(paths)


def prefixes(environ=None):
    """Return the search prefixes: ``AMENT_PREFIX_PATH`` entries, then ``sys.prefix``."""
    environ = os.environ if environ is None else environ
    found = [p for p in environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if not any(_same(p, sys.prefix) for p in found):
        found.append(sys.prefix)
    return found


def _same(a, b):
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def packages_with_prefixes(environ=None):
    """Return ``{package: prefix}`` for every indexed package (first prefix wins)."""
    result = {}
    for prefix in prefixes(environ):
        index = Path(prefix) / PACKAGES
        if not index.is_dir():
            continue
        for entry in sorted(index.iterdir()):
            if entry.is_file() and not entry.name.startswith('.'):
                result.setdefault(entry.name, prefix)
    return result


def package_prefix(package_name, environ=None):
    """Return the prefix of ``package_name``; raise :class:`PackageNotFound`."""
    for prefix in prefixes(environ):
        if (Path(prefix) / PACKAGES / package_name).is_file():
            return prefix
    raise PackageNotFound(package_name)


def executable_paths(package_name, environ=None):
    """Return the sorted executable files under ``<prefix>/lib/<package>``."""
    base = os.path.join(package_prefix(package_name, environ), 'lib', package_name)
    paths = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def executable_path(package_name, executable_name, environ=None):
    """Return the one executable called ``executable_name`` or None."""
    matches = [p for p in executable_paths(package_name, environ)
               if os.path.basename(p) == executable_name]
    if len(matches) > 1:
        raise MultipleExecutables(matches)
    return matches[0] if matches else None
