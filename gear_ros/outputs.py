"""
Output paths checked before anything starts: one line naming the problem, never a traceback.

:func:`check_output` for a file that a verb or node will create, :func:`check_directory` for a
directory it writes into. Both raise ``ValueError`` with a one-line message that names the
option and the path (shortened when over-long); callers turn it into their usage error (exit
code 2). Writability is tried, not guessed: a probe file is created and removed, so that
read-only file systems, missing permissions and over-long names are all caught the same way,
for root too (``os.access`` says yes to root on a directory without write permission).
"""
import os
from pathlib import Path

NAME_MAX = 255          # bytes in one path component (Linux, most file systems)
PATH_MAX = 4095         # bytes in a whole path


def shown(text, limit=80):
    """Return ``text`` shortened to ``limit`` characters for a message."""
    text = str(text)
    return text if len(text) <= limit else f'{text[:limit - 25]}...{text[-22:]}'


def _lengths(text, option):
    raw = os.fsencode(text)
    if len(raw) > PATH_MAX:
        raise ValueError(f'{option} {shown(text)}: path too long ({len(raw)} bytes, '
                         f'limit {PATH_MAX})')
    for part in Path(text).parts:
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            raise ValueError(f'{option} {shown(text)}: name too long ({size} bytes, '
                             f'limit {NAME_MAX})')


def check_output(path, option='--output', suffix=None):
    """
    Return ``Path(path)`` if a new file can be created there; raise ``ValueError`` otherwise.

    The file must end in ``suffix`` (if given) and must not exist; its directory must exist
    and take a new file.
    """
    text = os.fspath(path)
    if not text or '\0' in text:
        raise ValueError(f'{option}: expected a file name, got {text!r}')
    out = Path(text)
    if suffix is not None and out.suffix != suffix:
        raise ValueError(f'{option} {shown(text)}: the file name must end in {suffix}')
    _lengths(text, option)
    try:
        if out.exists() or out.is_symlink():
            raise ValueError(f'{option} {shown(text)}: exists already (remove it or choose '
                             'another name)')
        if not out.parent.is_dir():
            raise ValueError(f'{option} {shown(text)}: directory {shown(out.parent)} does not '
                             'exist')
        fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        os.close(fd)
        os.unlink(out)
    except OSError as exc:
        raise ValueError(f'{option} {shown(text)}: cannot create it: '
                         f'{exc.strerror or exc}') from None
    return out


def check_directory(path, option='--out', create=True):
    """Return ``Path(path)``, created if asked, if files can be written in it; else ValueError."""
    text = os.fspath(path)
    if not text or '\0' in text:
        raise ValueError(f'{option}: expected a directory, got {text!r}')
    _lengths(text, option)
    out = Path(text)
    try:
        if create:
            out.mkdir(parents=True, exist_ok=True)
        if not out.is_dir():
            raise ValueError(f'{option} {shown(text)}: not a directory')
        probe = out / f'.gear_ros_probe_{os.getpid()}'
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        raise ValueError(f'{option} {shown(text)}: not a directory') from None
    except OSError as exc:
        raise ValueError(f'{option} {shown(text)}: cannot write there: '
                         f'{exc.strerror or exc}') from None
    return out
