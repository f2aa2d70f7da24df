"""
The ``gear-ros`` command: one module per verb in this package, found automatically.

A verb module defines ``NAME`` (the verb), ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Bad arguments or values raise :class:`UsageError`, printed as one line
``gear-ros <verb>: error: ...`` with exit code 2 (argparse's convention), never a traceback.
"""
import argparse
import importlib
import os
import pkgutil
import sys


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


def _verb_modules():
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if not info.name.startswith('_'):
            module = importlib.import_module(f'{__name__}.{info.name}')
            if hasattr(module, 'NAME'):
                yield module


def build_parser():
    """Return the top-level parser with every verb module's sub-parser."""
    parser = argparse.ArgumentParser(
        prog='gear-ros', description='Spur gear time-delay feedback control: numerics and ROS 2.')
    verbs = parser.add_subparsers(dest='verb', metavar='VERB', required=True)
    for module in _verb_modules():
        sub = verbs.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run, _parser=sub)
    return parser


# Options whose values may start with '-' (``--sigma -0.3:0.3:41``, ``--set g2=-0.2`` is fine).
NEGATIVE_VALUE_OPTIONS = ('--sigma',)


def _join_negative_values(argv):
    out = []
    it = iter(argv)
    for token in it:
        if token in NEGATIVE_VALUE_OPTIONS:
            value = next(it, None)
            out.append(token if value is None else f'{token}={value}')
        else:
            out.append(token)
    return out


def main(argv=None):
    """Parse ``argv`` and run the verb; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        args._parser.exit(2, f'{args._parser.prog}: error: {exc}\n')
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                  # `gear-ros ... | head`: not an error
        sys.stdout = open(os.devnull, 'w')
        return 0


if __name__ == '__main__':
    sys.exit(main())
