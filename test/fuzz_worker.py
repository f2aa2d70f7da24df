"""
Run one file-reading verb over many MCAP files in one process (for test_fuzz_files.py).

``python fuzz_worker.py SPEC.json``: SPEC holds ``verb``, ``cases`` (``[name, path]``), ``tmp``
and ``out``. Each case runs in-process with fds 1 and 2 redirected to files (Rerun's Rust side
writes to fd 2 directly); the result per case is the exit code, stderr, stdout and an escaped
exception's traceback. Before each case its name goes to ``out + '.current'``, so a hang that
the caller's timeout catches is named.
"""
import contextlib
import json
import os
import sys
import tempfile
import traceback


def _argv(verb, path, tmp):
    if verb == 'recover':
        return ['recover', '--force', path, os.path.join(tmp, 'fixed.mcap')]
    if verb == 'to-rerun':
        return ['to-rerun', path, '-o', os.path.join(tmp, 'out.rrd')]
    if verb == 'ros2 bag info':
        return ['bag', 'info', path]
    return [verb, path]


def _call(verb, argv):
    if verb == 'ros2 bag info':
        from gear_ros.ros2cli import main
        rc = main(argv)
        if isinstance(rc, str):                 # sys.exit(message): stderr, exit 1
            print(rc, file=sys.stderr)
            return 1
        return int(rc or 0)
    from gear_ros.cli import build_parser, main
    if verb == 'replay':                       # the validation of `gear-ros replay`, no ROS
        from gear_ros.io.replay_options import check_options
        problem = check_options(build_parser().parse_args(argv))
        if problem:
            print(f'gear-ros replay: error: {problem}', file=sys.stderr)
            return 2
        return 0
    return main(argv)


def run_case(verb, path, tmp):
    """Return ``{'rc', 'stdout', 'stderr', 'traceback'}`` of one run."""
    result = {'traceback': ''}
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        try:
            try:
                result['rc'] = _call(verb, _argv(verb, path, tmp))
            except SystemExit as exc:
                result['rc'] = exc.code if isinstance(exc.code, int) else 1
            except BaseException:  # noqa: B902 - exactly what the fuzz test looks for
                result['rc'] = None
                result['traceback'] = traceback.format_exc()
            with contextlib.suppress(Exception):
                sys.stdout.flush()
                sys.stderr.flush()
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        out.seek(0)
        err.seek(0)
        result['stdout'] = out.read().decode('utf-8', 'replace')
        result['stderr'] = err.read().decode('utf-8', 'replace')
    return result


def main(spec_path):
    """Run every case of the spec; write the results JSON."""
    with open(spec_path) as f:
        spec = json.load(f)
    results = {}
    for name, path in spec['cases']:
        with open(spec['out'] + '.current', 'w') as f:
            f.write(name)
        results[name] = run_case(spec['verb'], path, spec['tmp'])
    with open(spec['out'], 'w') as f:
        json.dump(results, f)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
