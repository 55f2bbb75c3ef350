#!/usr/bin/env python3
"""Real-time host nodes over pseudo-terminals (ctest "pty_nodes"): 3 node processes + the air hub via
tools/run_nodes.py; checks AT replies over the pty, ranges within 0.1 m of the truth, a move, and that a
reboot is announced with a reset reason. Exits non-zero on the first failed check."""
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from run_nodes import NodeCluster  # noqa: E402

POSITIONS = {1: (0.0, 0.0, 0.0), 2: (3.0, 0.5, 0.0), 3: (0.0, 1.0, 4.0)}


def read_for(fd: int, seconds: float) -> str:
    end, out = time.monotonic() + seconds, b""
    while time.monotonic() < end:
        try:
            out += os.read(fd, 65536)
        except BlockingIOError:
            time.sleep(0.01)
    return out.decode(errors="replace")


def command(fd: int, line: str) -> str:
    read_for(fd, 0.05)
    os.write(fd, (line + "\r\n").encode())
    text = read_for(fd, 0.4)
    replies = [ln for ln in text.split("\r\n") if not ln.startswith("+RANGE:")]
    return "\n".join(ln for ln in replies if ln)


def check(cond: bool, what: str) -> None:
    if not cond:
        print("FAIL:", what)
        sys.exit(1)
    print("ok:", what)


def ranges(text: str) -> list[tuple[int, int, float]]:
    out = []
    for line in text.split("\r\n"):
        if line.startswith("+RANGE:1,"):
            f = line.split(":")[1].split(",")
            out.append((int(f[2]), int(f[3]), float(f[4])))
    return out


def main() -> int:
    build_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else None
    with NodeCluster(list(POSITIONS.items()), build_dir=build_dir, drift_ppm=[8, -6, 0]) as cluster:
        fds = {i: os.open(p, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK) for i, p in cluster.ptys.items()}
        check(command(fds[1], "AT+ID") == "+ID:1\nOK", "AT+ID reads back over the pty")
        check(command(fds[1], "AT+RATE 5").startswith("ERROR RATE: expected"), "bad RATE is rejected")
        text = read_for(fds[1], 2.5)
        got = ranges(text)
        peers = {p for _, p, _ in got}
        check(peers == {2, 3}, f"node 1 ranges with both neighbours within 2.5 s (got {sorted(peers)})")
        worst = max(abs(r - math.dist(POSITIONS[1], POSITIONS[p])) for _, p, r in got)
        check(worst < 0.1, f"{len(got)} ranges within 0.1 m of the truth (worst {worst:.4f} m)")
        cluster.move(2, (6.0, 0.5, 0.0))
        read_for(fds[1], 0.6)
        moved = [r for _, p, r in ranges(read_for(fds[1], 1.0)) if p == 2]
        check(bool(moved) and all(abs(r - 6.0) < 0.1 for r in moved), f"moved node ranges at 6 m ({moved[:3]})")
        reply = command(fds[3], "AT+REBOOT")
        check("+BOOT:1,0,3,0.1.0,software," in reply, f"reboot announced with its reset reason ({reply!r})")
        for fd in fds.values():
            os.close(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
