"""Conversion between the two file forms of a recording: directory of CSV files and ``.pblog``."""

from __future__ import annotations

from pathlib import Path

from locar.errors import RecordingError
from locar.io.model import Recording

PBLOG_SUFFIX = ".pblog"


def is_pblog(path: str | Path) -> bool:
    return Path(path).suffix == PBLOG_SUFFIX


def load_any(path: str | Path) -> Recording:
    """Reads a recording directory or a ``.pblog`` file (by suffix)."""
    from locar.io.pblog import read_pblog
    from locar.io.recording import read_recording

    return read_pblog(path) if is_pblog(path) else read_recording(path)


def convert(src: str | Path, dst: str | Path, *, up_axis: str = "y") -> str:
    """Converts ``src`` to ``dst``; the form of each is chosen by suffix (``.pblog`` = log, else directory).

    Returns a one-line summary. RecordingError if both sides have the same form or ``dst`` is ``src``.
    """
    from locar.io.pblog import write_pblog
    from locar.io.recording import write_recording

    src, dst = Path(src), Path(dst)
    if is_pblog(src) == is_pblog(dst):
        raise RecordingError(dst, "convert turns a recording directory into a .pblog file or back; "
                             "give exactly one path ending in .pblog")
    if src.resolve() == dst.resolve():
        raise RecordingError(dst, "destination is the source")
    rec = load_any(src)
    if is_pblog(dst):
        n = write_pblog(rec, dst)
        what = f"{n} messages"
    else:
        write_recording(rec, dst, up_axis=up_axis)
        what = f"recording directory (up_axis = {up_axis})"
    return (f"{src} -> {dst}: {what}; {len(rec.nodes)} nodes, {len(rec.vio)} VIO, {len(rec.ranges)} ranges, "
            f"{len(rec.groundtruth)} ground-truth rows")
