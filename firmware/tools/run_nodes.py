#!/usr/bin/env python3
"""Start N simulated LocAR boards (host build of the firmware) at given positions.

Each node is one ``locar_node`` process whose UART is a pseudo-terminal; their radios share one
``locar_air_hub`` process (real-time simulated air: time-of-flight from the positions, DW1000-like
timestamps, collisions). Ranges the nodes report are the true distances (noise-free air by default).

Command line (prints one line per node, then ``READY``, and runs until Ctrl-C / SIGTERM)::

    python3 firmware/tools/run_nodes.py 1@0,0,0 2@3,0,0 3@0,0,4 [--json] [--build-dir DIR]
        [--flash-dir DIR] [--seed S] [--hub-arg=--uwb-drop --hub-arg=0.1]

    NODE 1 /dev/pts/7 0.000,0.000,0.000
    ...
    READY

``--measure S`` instead reads every node's pseudo-terminal for S seconds (after 2 s of discovery),
prints the mean per-neighbour range rate and the worst error against the true distances, and exits.

From Python (e.g. a pytest fixture)::

    import sys; sys.path.insert(0, "firmware/tools")
    from run_nodes import NodeCluster
    with NodeCluster([(1, (0, 0, 0)), (2, (3, 0, 0))]) as cluster:
        port = cluster.ptys[1]          # open with pyserial at any baud rate
        cluster.move(2, (5, 0, 0))      # ranges follow within a ranging period

The binaries are built on first use (``cmake -S firmware -B build/firmware-host``) when missing.
"""
from __future__ import annotations

import argparse
import json
import os
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BUILD_DIR = REPO / "build" / "firmware-host"
HUB_MSG = struct.Struct("=BBBbHHQ3dqQ64s")  # hub_proto.h: hub_msg_t
HUB_MOVE = 11


class NodeClusterError(RuntimeError):
    """A node or the air hub failed to start."""


def build_host(build_dir: Path = DEFAULT_BUILD_DIR) -> Path:
    """Configure and build the host binaries if missing; returns the directory holding them."""
    bin_dir = Path(build_dir) / "ports" / "host"
    if not (bin_dir / "locar_node").exists() or not (bin_dir / "locar_air_hub").exists():
        subprocess.run(["cmake", "-S", str(REPO / "firmware"), "-B", str(build_dir)], check=True,
                       stdout=subprocess.DEVNULL)
        subprocess.run(["cmake", "--build", str(build_dir), "-j", "2", "--target", "locar_node", "locar_air_hub"],
                       check=True, stdout=subprocess.DEVNULL)
    return bin_dir


def _read_tagged_line(proc: subprocess.Popen, tag: str, timeout_s: float) -> str:
    """Waits for a stdout line starting with tag; returns the rest of the line."""
    deadline = time.monotonic() + timeout_s
    buf = b""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.05)
        if ready:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            buf += chunk
            for line in buf.decode(errors="replace").splitlines():
                if line.startswith(tag + " "):
                    return line[len(tag) + 1:].strip()
        elif proc.poll() is not None:
            break
    raise NodeClusterError(f"{proc.args[0]} did not report '{tag}' within {timeout_s} s "
                           f"(exit code {proc.poll()}, output {buf!r})")


class NodeCluster:
    """N node processes plus their air hub. ``ptys`` maps node id -> pseudo-terminal path."""

    def __init__(self, nodes: Sequence[tuple[int, Sequence[float]]], *, build_dir: Path | None = None,
                 flash_dir: Path | None = None, seed: int = 1, hub_args: Sequence[str] = (),
                 drift_ppm: Sequence[float] | None = None):
        ids = [int(i) for i, _ in nodes]
        if len(set(ids)) != len(ids) or any(not 1 <= i <= 0xFFFE for i in ids):
            raise ValueError(f"node ids must be unique and in 1..65534, got {ids}")
        self.nodes = [(int(i), tuple(float(c) for c in p)) for i, p in nodes]
        if any(len(p) != 3 for _, p in self.nodes):
            raise ValueError("each position must be (x, y, z) in metres")
        self.build_dir = Path(build_dir) if build_dir else DEFAULT_BUILD_DIR
        self.flash_dir = Path(flash_dir) if flash_dir else None
        self.seed = seed
        self.hub_args = list(hub_args)
        self.drift_ppm = list(drift_ppm) if drift_ppm else [0.0] * len(self.nodes)
        self.ptys: dict[int, str] = {}
        self._procs: list[subprocess.Popen] = []
        self._tmp: tempfile.TemporaryDirectory | None = None
        self.socket_path = ""

    def start(self) -> "NodeCluster":
        bin_dir = build_host(self.build_dir)
        self._tmp = tempfile.TemporaryDirectory(prefix="locar-air-")
        self.socket_path = os.path.join(self._tmp.name, "air.sock")
        try:
            hub = subprocess.Popen([str(bin_dir / "locar_air_hub"), "--socket", self.socket_path,
                                    "--seed", str(self.seed), *self.hub_args],
                                   stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
            self._procs.append(hub)
            _read_tagged_line(hub, "HUB", 10.0)
            for k, (node_id, pos) in enumerate(self.nodes):
                cmd = [str(bin_dir / "locar_node"), "--id", str(node_id), "--pos", ",".join(f"{c:.6f}" for c in pos),
                       "--hub", self.socket_path, "--seed", str(self.seed * 1000 + node_id),
                       "--drift", str(self.drift_ppm[k])]
                if self.flash_dir:
                    self.flash_dir.mkdir(parents=True, exist_ok=True)
                    cmd += ["--flash", str(self.flash_dir / f"node-{node_id}.flash")]
                proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
                self._procs.append(proc)
                self.ptys[node_id] = _read_tagged_line(proc, "PTY", 10.0)
        except BaseException:
            self.stop()
            raise
        return self

    def move(self, node_id: int, pos: Sequence[float]) -> None:
        """Moves a node in the simulated air (ranges change from the next exchange on)."""
        import socket

        msg = HUB_MSG.pack(HUB_MOVE, 0, 0, 0, int(node_id), 0, 0, *[float(c) for c in pos], 0, 0, b"")
        with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as s:
            s.connect(self.socket_path)
            s.send(msg)

    def stop(self) -> None:
        for proc in reversed(self._procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in reversed(self._procs):
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout:
                proc.stdout.close()
        self._procs.clear()
        if self._tmp:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "NodeCluster":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def measure(cluster: NodeCluster, seconds: float, warmup_s: float = 2.0) -> dict:
    """Reads all nodes' text reports for seconds after warmup_s; returns rate and error statistics."""
    import math

    fds = {i: os.open(p, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK) for i, p in cluster.ptys.items()}
    pos = dict(cluster.nodes)
    bufs = {i: b"" for i in fds}
    try:
        end_warmup = time.monotonic() + warmup_s
        end = end_warmup + seconds
        while time.monotonic() < end:
            for i, fd in fds.items():
                try:
                    chunk = os.read(fd, 65536)
                except BlockingIOError:
                    continue
                if time.monotonic() >= end_warmup:
                    bufs[i] += chunk
            time.sleep(0.02)
    finally:
        for fd in fds.values():
            os.close(fd)
    counts: dict[tuple[int, int], int] = {}
    worst = 0.0
    for i, buf in bufs.items():
        for line in buf.decode(errors="replace").split("\r\n"):
            if not line.startswith("+RANGE:1,"):
                continue
            f = line[7:].split(",")
            peer, range_m = int(f[3]), float(f[4])
            if peer in pos:
                counts[(i, peer)] = counts.get((i, peer), 0) + 1
                worst = max(worst, abs(range_m - math.dist(pos[i], pos[peer])))
    pairs = len(pos) * (len(pos) - 1)
    rate = sum(counts.values()) / seconds / pairs if pairs else 0.0
    return {"nodes": len(pos), "seconds": seconds, "per_neighbor_hz": rate, "pairs_with_ranges": len(counts),
            "pairs": pairs, "max_abs_err_m": worst}


def _parse_node(text: str) -> tuple[int, tuple[float, float, float]]:
    try:
        node_id, pos = text.split("@")
        x, y, z = (float(c) for c in pos.split(","))
        return int(node_id), (x, y, z)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ID@X,Y,Z (metres), got '{text}'") from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("nodes", nargs="+", type=_parse_node, metavar="ID@X,Y,Z")
    parser.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD_DIR)
    parser.add_argument("--flash-dir", type=Path, default=None, help="keep each node's settings in a file here")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--hub-arg", action="append", default=[], help="extra locar_air_hub argument (repeat)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per node")
    parser.add_argument("--measure", type=float, default=0.0, metavar="S",
                        help="measure per-neighbour rate and error for S seconds, print them and exit")
    args = parser.parse_args(argv)
    cluster = NodeCluster(args.nodes, build_dir=args.build_dir, flash_dir=args.flash_dir, seed=args.seed,
                          hub_args=args.hub_arg)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    with cluster:
        if args.measure > 0:
            print(json.dumps(measure(cluster, args.measure)))
            return 0
        for node_id, pos in cluster.nodes:
            if args.json:
                print(json.dumps({"id": node_id, "pty": cluster.ptys[node_id], "pos": list(pos)}))
            else:
                print(f"NODE {node_id} {cluster.ptys[node_id]} {pos[0]:.3f},{pos[1]:.3f},{pos[2]:.3f}")
        print("READY", flush=True)
        try:
            while not stop:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
