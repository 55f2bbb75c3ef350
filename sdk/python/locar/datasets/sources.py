"""Open whatever the user points a command at: a recording directory, a ROS 2 bag, or a CSV range table."""

from __future__ import annotations

from pathlib import Path

from locar.datasets.range_tables import RangePairs, pairs_from_recording, read_range_table
from locar.errors import DatasetError
from locar.io.model import Recording


def source_kind(path: str | Path) -> str:
    """``"recording"`` (directory with meta.toml), ``"bag"`` (with metadata.yaml) or ``"table"`` (a file)."""
    path = Path(path)
    if path.is_dir() and (path / "meta.toml").is_file():
        return "recording"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return "bag"
    if path.is_file() and path.suffix == ".db3":
        return "bag"
    if path.is_file():
        return "table"
    raise DatasetError(
        f"{path}: not a recording directory (meta.toml), a ROS 2 bag (metadata.yaml) or a CSV range table"
    )


def load_recording(path: str | Path, *, synthesize_vio: str = "arkit-typical", seed: int = 0) -> Recording:
    """A recording from a recording directory or a TIERS-layout bag (VIO synthesized where none)."""
    kind = source_kind(path)
    if kind == "recording":
        from locar.io.recording import read_recording

        return read_recording(path)
    if kind == "bag":
        from locar.datasets.tiers import import_tiers_bag

        return import_tiers_bag(path, synthesize_vio_preset=synthesize_vio, seed=seed)
    raise DatasetError(f"{path}: a CSV range table has no poses; pass a recording directory or a bag")


def load_pairs(path: str | Path) -> RangePairs:
    """Ranges with true distances from a CSV table, a recording with ground truth, or a bag with mocap."""
    if source_kind(path) == "table":
        return read_range_table(path)
    return pairs_from_recording(load_recording(path, synthesize_vio="none"))
