#!/usr/bin/env python3
"""Real-time host nodes over pseudo-terminals (ctest "pty_nodes"): 3 node processes + the air hub via
tools/run_nodes.py; checks AT replies over the pty, ranges within 0.1 m of the truth, a move, and that a
reboot is announced with a reset reason. Exits non-zero on the first failed check."""
import math
import os
import re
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


def command(fd: int, line: str, timeout_s: float = 5.0) -> str:
    """Sends a command; returns its reply lines (async +RANGE lines removed) once OK/ERROR arrived."""
    read_for(fd, 0.05)
    os.write(fd, (line + "\r\n").encode())
    end, text = time.monotonic() + timeout_s, ""
    while time.monotonic() < end:
        text += read_for(fd, 0.05)
        replies = [ln for ln in text.split("\r\n") if ln and not ln.startswith("+RANGE:")]
        if any(ln == "OK" or ln.startswith("ERROR") for ln in replies):
            if not line.endswith("REBOOT") or any(ln.startswith("+BOOT:") for ln in replies):
                return "\n".join(replies)
    return "\n".join(ln for ln in text.split("\r\n") if ln and not ln.startswith("+RANGE:"))


def read_until(fd: int, done, timeout_s: float, binary: bool = False):
    """Reads until done(accumulated) is true or the timeout (a loaded CI machine may be slow)."""
    end, acc = time.monotonic() + timeout_s, (b"" if binary else "")
    while time.monotonic() < end and not done(acc):
        acc += read_bytes(fd, 0.1) if binary else read_for(fd, 0.1)
    return acc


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


def crc16_ccitt(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def frames(data: bytes) -> list[tuple[int, bytes]]:
    """Reference decoder of the binary host frames ('@', version, type, u16 length, payload, CRC-16)."""
    out, i = [], 0
    while i + 7 <= len(data):
        if data[i] != 0x40 or data[i + 1] != 1:
            i += 1
            continue
        n = int.from_bytes(data[i + 3:i + 5], "little")
        end = i + 5 + n + 2
        if end > len(data):
            break
        if int.from_bytes(data[end - 2:end], "little") == crc16_ccitt(data[i + 1:i + 5 + n]):
            out.append((data[i + 2], data[i + 5:i + 5 + n]))
            i = end
        else:
            i += 1
    return out


def read_bytes(fd: int, seconds: float) -> bytes:
    end, out = time.monotonic() + seconds, b""
    while time.monotonic() < end:
        try:
            out += os.read(fd, 65536)
        except BlockingIOError:
            time.sleep(0.01)
    return out


def main() -> int:
    build_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else None
    with NodeCluster(list(POSITIONS.items()), build_dir=build_dir, drift_ppm=[8, -6, 0]) as cluster:
        fds = {i: os.open(p, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK) for i, p in cluster.ptys.items()}
        check(command(fds[1], "AT+ID") == "+ID:1\nOK", "AT+ID reads back over the pty")
        check(command(fds[1], "AT+RATE 5").startswith("ERROR RATE: expected"), "bad RATE is rejected")
        text = read_until(fds[1], lambda t: {p for _, p, _ in ranges(t)} == {2, 3}, 10.0)
        text += read_for(fds[1], 1.0)
        got = ranges(text)
        peers = {p for _, p, _ in got}
        check(peers == {2, 3}, f"node 1 ranges with both neighbours (got {sorted(peers)})")
        worst = max(abs(r - math.dist(POSITIONS[1], POSITIONS[p])) for _, p, r in got)
        check(worst < 0.1, f"{len(got)} ranges within 0.1 m of the truth (worst {worst:.4f} m)")
        cluster.move(2, (6.0, 0.5, 0.0))
        moved_to = math.dist(POSITIONS[1], (6.0, 0.5, 0.0))
        read_until(fds[1], lambda t: any(p == 2 and abs(r - moved_to) < 0.1 for _, p, r in ranges(t)), 10.0)
        moved = [r for _, p, r in ranges(read_for(fds[1], 1.0)) if p == 2]
        check(bool(moved) and all(abs(r - moved_to) < 0.1 for r in moved), f"moved node ranges at 6.02 m ({moved[:3]})")
        os.write(fds[1], b"AT+FORMAT 2\r\n")
        got = frames(read_until(fds[1], lambda b: any(t == 0x02 for t, _ in frames(b)), 10.0, binary=True))
        entries = []
        for ftype, payload in got:
            if ftype == 0x02:
                for k in range(payload[6]):
                    e = payload[7 + 12 * k: 19 + 12 * k]
                    entries.append((int.from_bytes(e[0:2], "little"), int.from_bytes(e[2:6], "little", signed=True)))
        check(any(t == 0x01 for t, _ in got), "FORMAT 2: the reply arrives as a REPLY frame")
        check(bool(entries) and all(abs(mm / 1000 - (moved_to if p == 2 else math.dist(POSITIONS[1], POSITIONS[p])))
                                     < 0.1 for p, mm in entries), f"FORMAT 2: {len(entries)} binary range entries correct")
        try:
            from locar.v1 import envelope_pb2
        except ImportError:
            envelope_pb2 = None
        if envelope_pb2 is not None:
            os.write(fds[1], b"AT+FORMAT 3\r\n")
            got = frames(read_until(fds[1], lambda b: any(t == 0x06 for t, _ in frames(b)), 10.0, binary=True))
            samples = []
            for ftype, payload in got:
                if ftype != 0x06:
                    continue
                i = 0
                while i < len(payload):  # varint length + Envelope
                    n, shift = 0, 0
                    while True:
                        b = payload[i]
                        i += 1
                        n |= (b & 0x7F) << shift
                        shift += 7
                        if not b & 0x80:
                            break
                    samples.append(envelope_pb2.Envelope.FromString(payload[i:i + n]).range)
                    i += n
            check(bool(samples) and all("1" in (s.initiator_id, s.responder_id) for s in samples),
                  f"FORMAT 3: {len(samples)} locar.v1.Envelope range records decode with the contract's code")
        os.write(fds[1], b"AT+FORMAT 0\r\n")
        reply = command(fds[3], "AT+REBOOT")
        # t_ms is wall time since the reboot: under load it is not always 0
        check(re.search(r"\+BOOT:1,\d+,3,0\.1\.0,software,", reply) is not None, f"reboot announced with its reset reason ({reply!r})")
        for fd in fds.values():
            os.close(fd)
    # settings survive a power cycle of the process (--flash files)
    import tempfile
    with tempfile.TemporaryDirectory() as flash_dir:
        with NodeCluster([(5, (0, 0, 0))], build_dir=build_dir, flash_dir=Path(flash_dir)) as cluster:
            fd = os.open(cluster.ptys[5], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            check(command(fd, "AT+RATE 250") == "OK", "AT+RATE 250 accepted")
            os.close(fd)
        with NodeCluster([(5, (0, 0, 0))], build_dir=build_dir, flash_dir=Path(flash_dir)) as cluster:
            fd = os.open(cluster.ptys[5], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            banner = command(fd, "AT+REBOOT")
            check("software,loaded" in banner, f"settings loaded from flash after a restart ({banner!r})")
            check(command(fd, "AT+RATE") == "+RATE:250\nOK", "RATE persisted across process restarts")
            os.close(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
