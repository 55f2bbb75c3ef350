"""Checks of the paths a command reads or writes, so that a path that cannot be used ends in a
:class:`~locar.errors.FileAccessError` naming the option and the path (one line, exit 1), and a long
run (simulation, evaluation, recording) fails *before* it starts rather than when it writes."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from locar.errors import FileAccessError


def os_reason(err: OSError) -> str:
    """What the operating system said, without the errno prefix (``No such file or directory``)."""
    return err.strerror or str(err) or type(err).__name__


def check_output_dir(path: str | Path, option: str) -> None:
    """Raise unless ``path`` is, or can be created as, a writable directory. Leaves nothing behind:
    directories created for the check are removed again (the command creates them when it writes)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise FileAccessError(p, "exists and is not a directory; choose another output path", option=option)
    try:
        _probe_dir(p)
    except OSError as err:
        raise FileAccessError(p, f"cannot create or write this directory: {os_reason(err)}", option=option) from err


def _probe_dir(p: Path) -> None:
    """Create ``p`` (and missing parents), write a file in it, and remove all that again; OSError if not possible."""
    created: list[Path] = []
    q = p
    while not q.exists() and q != q.parent:
        created.append(q)
        q = q.parent
    try:
        for d in reversed(created):
            d.mkdir()
        fd, probe = tempfile.mkstemp(dir=p, prefix=".locar-write-check-")
        os.close(fd)
        os.unlink(probe)
    finally:
        for d in created:  # deepest first
            try:
                d.rmdir()
            except OSError:
                pass


def check_output_file(path: str | Path, option: str) -> None:
    """Raise unless ``path`` can be written as a file (its parent directory is created when needed).
    An existing file is left untouched; a file created for the check is removed again."""
    p = Path(path)
    if p.is_dir():
        raise FileAccessError(p, "is a directory; give a file path", option=option)
    if p.exists():
        if not p.is_file():  # /dev/stdout, a FIFO...: opening it here could block or consume it
            return
        try:
            with open(p, "ab"):
                pass
        except OSError as err:
            raise FileAccessError(p, f"cannot write: {os_reason(err)}", option=option) from err
        return
    try:
        _probe_dir(p.parent)
    except OSError as err:
        raise FileAccessError(p, f"cannot create a file here: {os_reason(err)}", option=option) from err


def check_input_file(path: str | Path, option: str) -> None:
    """Raise unless ``path`` is a readable file."""
    p = Path(path)
    if p.is_dir():
        raise FileAccessError(p, "is a directory; give a file path", option=option)
    try:
        with open(p, "rb"):
            pass
    except OSError as err:
        raise FileAccessError(p, f"cannot read: {os_reason(err)}", option=option) from err


@contextmanager
def writing(path: str | Path, option: str) -> Iterator[None]:
    """Turn an OSError raised while writing ``path`` (a file or a directory of files) into a
    FileAccessError naming ``option`` and the path."""
    try:
        yield
    except OSError as err:
        inner = f" {err.filename}" if err.filename and str(err.filename) != str(path) else ""
        raise FileAccessError(path, f"cannot write{inner}: {os_reason(err)}", option=option) from err
