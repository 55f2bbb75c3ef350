#!/usr/bin/env python3
"""Regenerate the checked-in Python code of the locar.v1 contract.

    python3 scripts/gen_proto.py            # proto/ -> sdk/python/locar/v1/*_pb2.py, *_pb2.pyi, *_pb2_grpc.py

Uses grpcio-tools (pinned in pyproject's [dev] extra, because the generated text embeds the
generator's version and the staleness test compares byte for byte). Never edit the output by hand.
``generate(proto_root, out_dir)`` is importable so tests can regenerate into a temporary directory.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PROTO_ROOT = REPO / "proto"
OUT_DIR = REPO / "sdk" / "python"
PACKAGE_DIR = Path("locar") / "v1"


class GenerationError(RuntimeError):
    """protoc rejected the contract."""


def proto_files(proto_root: Path) -> list[Path]:
    """The contract's .proto files, relative to ``proto_root``, sorted."""
    return sorted(p.relative_to(proto_root) for p in (proto_root / PACKAGE_DIR).glob("*.proto"))


def generate(proto_root: Path = PROTO_ROOT, out_dir: Path = OUT_DIR) -> list[Path]:
    """Run protoc (grpcio-tools) on every ``proto_root/locar/v1/*.proto`` into ``out_dir``.

    Output lands in ``out_dir/locar/v1/`` so generated imports read ``from locar.v1 import ...``.
    Returns the generated files. Raises GenerationError when protoc fails.
    """
    from importlib.resources import files

    from grpc_tools import protoc

    proto_root = Path(proto_root).resolve()
    out_dir = Path(out_dir).resolve()
    sources = proto_files(proto_root)
    if not sources:
        raise GenerationError(f"no .proto files under {proto_root / PACKAGE_DIR}")
    (out_dir / PACKAGE_DIR).mkdir(parents=True, exist_ok=True)
    well_known = str(files("grpc_tools") / "_proto")
    args = [
        "grpc_tools.protoc",
        f"--proto_path={proto_root}",
        f"--proto_path={well_known}",
        f"--python_out={out_dir}",
        f"--pyi_out={out_dir}",
        f"--grpc_python_out={out_dir}",
        *[str(s) for s in sources],
    ]
    # protoc resolves sources relative to a proto_path, which keeps the import paths stable.
    cwd = os.getcwd()
    os.chdir(proto_root)
    try:
        rc = protoc.main(args)
    finally:
        os.chdir(cwd)
    if rc != 0:
        raise GenerationError(f"protoc failed with exit code {rc} (see its messages above)")
    out = []
    for src in sources:
        stem = src.with_suffix("")
        for suffix in ("_pb2.py", "_pb2.pyi", "_pb2_grpc.py"):
            out.append(out_dir / f"{stem}{suffix}")
    return out


def generated_files(out_dir: Path = OUT_DIR) -> list[Path]:
    """Generated files currently present in ``out_dir/locar/v1`` (sorted)."""
    d = Path(out_dir) / PACKAGE_DIR
    return sorted(p for p in d.iterdir() if p.name.endswith(("_pb2.py", "_pb2.pyi", "_pb2_grpc.py")))


def stale_files(proto_root: Path, checked_in_root: Path, scratch_dir: Path) -> list[str]:
    """Which generated files under ``checked_in_root/locar/v1`` differ from a fresh generation.

    Regenerates ``proto_root`` into ``scratch_dir`` (must be empty or absent) and compares byte for
    byte. Returns sorted messages ("stale: X", "missing: X", "extra: X"); empty means up to date.
    """
    fresh = {p.name: p for p in (Path(f) for f in generate(proto_root, scratch_dir))}
    current = {p.name: p for p in generated_files(checked_in_root)}
    problems = []
    for name in sorted(set(fresh) | set(current)):
        if name not in current:
            problems.append(f"missing: {PACKAGE_DIR / name}")
        elif name not in fresh:
            problems.append(f"extra: {PACKAGE_DIR / name} (no .proto generates it)")
        elif fresh[name].read_bytes() != current[name].read_bytes():
            problems.append(f"stale: {PACKAGE_DIR / name}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--proto-root", type=Path, default=PROTO_ROOT)
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="output root (package dirs below it)")
    args = parser.parse_args(argv)
    # Remove stale outputs of deleted .proto files first.
    target = args.out / PACKAGE_DIR
    if target.is_dir():
        for old in generated_files(args.out):
            old.unlink()
    try:
        written = generate(args.proto_root, args.out)
    except GenerationError as err:
        print(f"gen_proto: {err}", file=sys.stderr)
        return 1
    for path in written:
        print(path.relative_to(args.out.resolve()) if path.is_relative_to(args.out.resolve()) else path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
