"""The serial backend against the LocAR firmware's host build: real node processes on pseudo-terminals
sharing the simulated air (firmware/ports/host: locar_air_hub + one locar_node per node).

The test configures every node with AT commands through :class:`SerialLink`, reads their ranges
(one node in each report format), and compares them with the truth: the distances between the
positions the nodes were started at (the air model is noise-free by default, antenna delays
calibrated). Then it "unplugs" one board (kills its process: the pty vanishes) and plugs it back
(restarts it on the same symlink with the same flash file): the link reconnects, sees the reboot,
restarts the radios and the ranges keep coming. Skipped only when cmake or a C compiler is missing.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import termios
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from locar.driver.base import NeighbourEvent, RangeReading, board_node_id
from locar.driver.serial_link import SerialLink

REPO = Path(__file__).resolve().parents[2]
START_POSITIONS = {1: (0.0, 0.0, 0.0), 2: (3.0, 4.0, 0.0), 3: (0.5, -2.0, 1.5)}
POSITIONS = dict(START_POSITIONS)  # where the nodes are now (Air.move changes it)
DRIFT_PPM = {1: 0.0, 2: 12.0, 3: -20.0}  # crystal offsets: DS-TWR must cancel them
FORMATS = {1: "text", 2: "json", 3: "protobuf"}  # FORMAT 2 ("binary"): the other tests

pytestmark = pytest.mark.slow


def _build(build_dir: Path) -> Path:
    if not (build_dir / "CMakeCache.txt").exists():
        subprocess.run(["cmake", "-S", str(REPO / "firmware"), "-B", str(build_dir), "-DCMAKE_BUILD_TYPE=Release"],
                       check=True, capture_output=True, text=True, timeout=300)
    subprocess.run(["cmake", "--build", str(build_dir), "--target", "locar_node", "locar_air_hub", "-j", "2"],
                   check=True, capture_output=True, text=True, timeout=600)
    return build_dir / "ports" / "host"


def _fresh_shared_binaries(bin_dir: Path) -> list[Path] | None:
    binaries = [bin_dir / "locar_node", bin_dir / "locar_air_hub"]
    if not all(b.is_file() and os.access(b, os.X_OK) for b in binaries):
        return None
    sources = [p for p in (REPO / "firmware").rglob("*") if p.suffix in (".c", ".h", ".txt", ".cmake") and p.is_file()]
    newest_source = max(p.stat().st_mtime for p in sources)
    return binaries if min(b.stat().st_mtime for b in binaries) > newest_source else None


@pytest.fixture(scope="session")
def firmware_bin(tmp_path_factory):
    if shutil.which("cmake") is None or (shutil.which("cc") or shutil.which("gcc")) is None:
        pytest.skip("cmake and a C compiler are needed to build the firmware's host port (scripts/install-test-deps.sh)")
    if not (REPO / "firmware" / "ports" / "host" / "node_main.c").exists():
        pytest.skip("this checkout has no firmware host port (firmware/ports/host/node_main.c)")
    # `make test` builds build/firmware-host before pytest: copy its binaries when they are newer than
    # every firmware source. Otherwise build in a private tree: two builds running in one tree at once
    # (another engineer's, the firmware's own work) break each other.
    fresh = _fresh_shared_binaries(REPO / "build" / "firmware-host" / "ports" / "host")
    if fresh is not None:
        target = tmp_path_factory.mktemp("firmware-bin")
        for binary in fresh:
            shutil.copy2(binary, target / binary.name)
        return target
    try:
        return _build(tmp_path_factory.mktemp("firmware-host"))
    except subprocess.CalledProcessError as err:
        pytest.fail(f"the firmware host build failed:\n{err.stdout}\n{err.stderr}")


class Air:
    """An air hub and node processes in a short private directory (Unix socket paths are short)."""

    def __init__(self, bin_dir: Path) -> None:
        self.bin = bin_dir
        self.dir = Path(tempfile.mkdtemp(prefix="locar-air-"))
        self.socket = self.dir / "air.sock"
        self.nodes: dict[int, subprocess.Popen] = {}
        self.hub = subprocess.Popen([str(bin_dir / "locar_air_hub"), "--socket", str(self.socket)],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = self.hub.stdout.readline()
        assert line.startswith("HUB "), f"air hub did not start: {line!r}"

    def link_path(self, node: int) -> Path:
        return self.dir / f"node{node}"

    def start(self, node: int) -> None:
        x, y, z = POSITIONS[node]
        proc = subprocess.Popen(
            [str(self.bin / "locar_node"), "--id", str(node), "--pos", f"{x},{y},{z}", "--hub", str(self.socket),
             "--link", str(self.link_path(node)), "--flash", str(self.dir / f"flash{node}.bin"),
             "--drift", str(DRIFT_PPM[node]), "--seed", str(node)],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        line = proc.stdout.readline()
        assert line.startswith("PTY "), f"node {node} did not start: {line!r}"
        self.nodes[node] = proc

    def move(self, node: int, pos: tuple[float, float, float]) -> None:
        """HUB_MOVE (firmware/ports/host/hub_proto.h): the hub moves the node in its air model."""
        msg = struct.pack("=BBBbHHQ3dqQ64s", 11, 0, 0, 0, node, 0, 0, *pos, 0, 0, b"")
        with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as sock:
            sock.connect(str(self.socket))
            sock.send(msg)
        POSITIONS[node] = pos

    def kill(self, node: int) -> None:
        proc = self.nodes.pop(node)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)

    def close(self) -> None:
        for node in list(self.nodes):
            self.kill(node)
        self.hub.send_signal(signal.SIGTERM)
        self.hub.wait(timeout=5)
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def air(firmware_bin):
    POSITIONS.clear()
    POSITIONS.update(START_POSITIONS)
    a = Air(firmware_bin)
    yield a
    a.close()


def _truth(a: int, b: int) -> float:
    return math.dist(POSITIONS[a], POSITIONS[b])


def _drain(links: dict[int, SerialLink], seconds: float) -> dict[int, list]:
    out: dict[int, list] = defaultdict(list)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        idle = True
        for node, link in links.items():
            event = link.poll(0.0)
            if event is not None:
                out[node].append(event)
                idle = False
        if idle:
            time.sleep(0.01)
    return out


def test_nodes_configured_over_at_commands_range_to_the_true_distances(air):
    for node in POSITIONS:
        air.start(node)
    links = {node: SerialLink(str(air.link_path(node)), command_timeout_s=3.0, reconnect_interval_s=0.1) for node in POSITIONS}
    try:
        for node, link in links.items():
            link.open(timeout_s=5)
            assert link.version()["report"] == "1"
            link.set_id(node)  # the id it already has: the command round trip is what is tested
            link.set_format(FORMATS[node])
            link.set_rate(100)
            link.set_timeout(5000)
            link.set_stream_mode(updated_only=node != 1)  # node 1: STREAMMODE 0 repeats latest ranges
            assert link.board_id == node and link.node_id == board_node_id(node)
        for link in links.values():
            link.start_uwb()
        events = _drain(links, 3.5)

        for node, link in links.items():
            ranges = [e for e in events[node] if isinstance(e, RangeReading)]
            by_peer: dict[int, list[float]] = defaultdict(list)
            for r in ranges:
                assert link.node_id in (r.initiator, r.responder)
                peer = r.responder if r.initiator == link.node_id else r.initiator
                by_peer[int(peer, 16)].append(r.distance_m)
            assert set(by_peer) == set(POSITIONS) - {node}, (node, dict(by_peer))
            for peer, values in by_peer.items():
                values = np.array(values)
                assert len(values) >= 5, (node, peer, len(values))
                # noise-free air, calibrated antenna delays: millimetres from the truth
                assert abs(float(np.median(values)) - _truth(node, peer)) < 0.01, (node, peer, values)
                assert np.all(np.abs(values - _truth(node, peer)) < 0.05), (node, peer, values)
            assert link.decoder.skipped_bytes == 0 and link.decoder.bad_lines == 0, (node, link.decoder)
            assert link.reboots == 0
            # no measurement twice (STREAMMODE 0's repeats are dropped by the link)
            stamps = [(r.initiator, r.responder, r.board_time_s) for r in ranges]
            assert len(stamps) == len(set(stamps)), node
            # host times: on the host clock, close to now
            assert all(abs(r.host_time_s - time.time()) < 10.0 for r in ranges)

        assert links[1].repeated_reports > 0 and links[2].repeated_reports == 0
        neighbours = {n.address: n for n in links[1].neighbors()}
        assert set(neighbours) == {2, 3}
        assert neighbours[2].range_m == pytest.approx(_truth(1, 2), abs=0.05)
        status = links[1].status()
        assert status["state"] == "active" and status["neighbors"] == 2
        counters = links[1].counters()
        # node 1 hears the others' adverts and the frames of their exchanges with each other
        assert counters["adverts_heard"] > 0 and counters["foreign_frames"] > 0, counters
        assert counters["bad_lines"] == 0 and counters["uart_rx_dropped"] == 0, counters
        assert counters["bad_frames"] >= status["bad_frames"], (counters, status)  # one counter, read later
    finally:
        for link in links.values():
            link.close()


def test_unplug_and_replug_of_a_firmware_node_keeps_the_stream(air):
    for node in (1, 2):
        air.start(node)
    links = {node: SerialLink(str(air.link_path(node)), command_timeout_s=3.0, reconnect_interval_s=0.1) for node in (1, 2)}
    try:
        for node, link in links.items():
            link.open(timeout_s=5)
            link.set_format("binary")
            link.set_rate(100)
            # boots with BLE only: after the restart, ranging resumes only because the link restarts it
            link.set_boot_mode("ble")
            link.start_uwb()
        before = _drain(links, 1.5)
        assert any(isinstance(e, RangeReading) for e in before[2])
        air.kill(2)  # the USB device vanishes: its pty is gone
        time.sleep(0.5)
        air.start(2)  # and comes back as a freshly booted board behind the same path
        after = _drain(links, 4.0)
        kinds = [e.kind for e in after[2] if isinstance(e, NeighbourEvent)]
        assert kinds[:1] == ["disconnected"] and "connected" in kinds and "board_reboot" in kinds, kinds
        reboot_at = kinds.index("board_reboot")
        later = after[2][[i for i, e in enumerate(after[2]) if isinstance(e, NeighbourEvent)][reboot_at] :]
        resumed = [e for e in later if isinstance(e, RangeReading)]
        assert len(resumed) >= 5, "ranging resumed after the replug (radios restarted by the link)"
        assert all(abs(r.distance_m - _truth(1, 2)) < 0.05 for r in resumed)
        assert all(r.board_time_s < 5.0 for r in resumed)  # the new boot's clock
        assert links[2].status()["settings"] == "loaded"  # the settings came back from flash
        # node 1 kept ranging with node 2 across the gap
        assert any(isinstance(e, RangeReading) for e in after[1][-10:])
        assert links[2].disconnects == 1 and links[2].reboots == 1
    finally:
        for link in links.values():
            link.close()


def test_antenna_delay_calibration_moves_the_range_by_the_predicted_amount(air):
    for node in (1, 2):
        air.start(node)
    links = {node: SerialLink(str(air.link_path(node)), command_timeout_s=3.0) for node in (1, 2)}
    try:
        for link in links.values():
            link.open(timeout_s=5)
            link.set_format("binary")
        delta_ticks = 64  # one board under-compensates its TX and RX delays by 64 ticks each
        links[2].calibrate(16436 - delta_ticks)
        for link in links.values():
            link.start_uwb()
        events = _drain(links, 2.0)
        values = np.array([e.distance_m for e in events[1] if isinstance(e, RangeReading)])
        # the round trip gains 2 x 64 ticks, the one-way time of flight 64 ticks of 15.65 ps
        expected = _truth(1, 2) + delta_ticks / (128 * 499.2e6) * 299_702_547.0
        assert len(values) >= 5 and abs(float(np.median(values)) - expected) < 0.01, (values, expected)
    finally:
        for link in links.values():
            link.close()


def test_ranges_follow_a_node_moved_in_the_air(air):
    for node in (1, 2):
        air.start(node)
    link = SerialLink(str(air.link_path(1)), command_timeout_s=3.0)
    try:
        link.open(timeout_s=5)
        link.set_format("binary")
        link.start_uwb()
        _drain({1: link}, 1.0)
        air.move(2, (6.0, 8.0, 0.0))  # 5 m -> 10 m away
        moved_at = time.time()
        events = _drain({1: link}, 1.5)[1]
    finally:
        link.close()
    later = np.array([e.distance_m for e in events if isinstance(e, RangeReading) and e.host_time_s > moved_at + 0.3])
    assert len(later) >= 5 and np.all(np.abs(later - 10.0) < 0.05), later


def _read_until(fd: int, done, timeout_s: float = 10.0, out: bytes = b"") -> bytes:
    """Reads the pty onto ``out`` until done(accumulated bytes) holds; fails the test at the timeout."""
    deadline = time.monotonic() + timeout_s
    while not done(out):
        assert time.monotonic() < deadline, f"no complete reply within {timeout_s} s: {out[-200:]!r}"
        try:
            out += os.read(fd, 65536)
        except BlockingIOError:
            time.sleep(0.005)
    return out


def _read_while_arriving(fd: int, idle_s: float) -> bytes:
    """Reads the pty until nothing arrived for ``idle_s``."""
    out, quiet_since = b"", time.monotonic()
    while time.monotonic() - quiet_since < idle_s:
        try:
            out += os.read(fd, 65536)
            quiet_since = time.monotonic()
        except BlockingIOError:
            time.sleep(0.005)
    return out


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:
            time.sleep(0.001)


@contextlib.contextmanager
def lone_node(firmware_bin: Path, link_path: Path, node_id: int):
    """A node without an air hub (its radios silent) on a pty at ``link_path``; SIGTERM at the end."""
    proc = subprocess.Popen([str(firmware_bin / "locar_node"), "--id", str(node_id), "--link", str(link_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout.readline().startswith("PTY ")
        yield proc
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)


def _pending(fd: int) -> int:
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def test_status_counts_the_bytes_a_node_dropped_while_nobody_read_its_pty(firmware_bin, tmp_path):
    # a lone node (no air hub): no ranges, so every byte it writes is a reply to what is sent here
    link_path = tmp_path / "node5"
    with lone_node(firmware_bin, link_path, 5):
        fd = os.open(link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _write_all(fd, b"AT+HELP\r\n")  # after the boot banner: in step at a line end
            help_reply = _read_until(fd, lambda b: b.endswith(b"\r\nOK\r\n") and b"+HELP:" in b)
            help_reply = help_reply[help_reply.index(b"+HELP:"):]
            assert help_reply.count(b"\r\n") == 2 and b"+STATUS:" not in help_reply
            # 2000 replies (about 500 KB) and nobody reading: far more than a pty buffers (tens of KB)
            burst = 2000
            _write_all(fd, b"AT+HELP\r\n" * burst)
            last, stable_since, deadline = -1, time.monotonic(), time.monotonic() + 10.0
            while time.monotonic() - stable_since < 0.3 and time.monotonic() < deadline:
                pending = _pending(fd)  # the node has answered everything once this stops changing
                if pending != last:
                    last, stable_since = pending, time.monotonic()
                time.sleep(0.02)
            out = _read_while_arriving(fd, 0.2)  # what the pty kept: room again for the reply to come
            # replies come in order: the +STATUS line follows every byte of the burst not dropped
            _write_all(fd, b"AT+STATUS\r\n")
            out = _read_until(fd, lambda b: b"+STATUS:" in b and b.endswith(b"\r\nOK\r\n"), out=out)
            delivered = out.index(b"+STATUS:")  # a partly written reply may end without its line end
            status_line = out[delivered:].split(b"\r\n", 1)[0].decode()
            fields = dict(item.split("=", 1) for item in status_line[len("+STATUS:"):].split(","))
            dropped = int(fields["uart_dropped"])
            assert dropped > 0, status_line
            assert delivered + dropped == burst * len(help_reply), (delivered, dropped)  # every byte accounted for
        finally:
            os.close(fd)
        link = SerialLink(str(link_path), command_timeout_s=3.0)
        try:
            link.open(timeout_s=5)
            status = link.status()
            assert status["uart_dropped"] == dropped  # the driver reads the new key, as an int
            assert status["settings"] == "defaults-empty"  # and the keys before it as before
            link.reboot()
            assert link.status()["uart_dropped"] == 0  # counted since boot, as every other counter
        finally:
            link.close()


def test_counters_count_the_command_lines_a_node_discarded(firmware_bin, tmp_path):
    # a lone node (no air hub): its radios are silent, so only the UART counters can move
    link_path = tmp_path / "node6"
    with lone_node(firmware_bin, link_path, 6):
        fd = os.open(link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            # what SerialLink never sends (it refuses such lines): one too long, one with a control byte
            _write_all(fd, b"AT+ID " + b"9" * 200 + b"\r\n" + b"AT+ID\x01\r\n" + b"\r\n")
            out = _read_until(fd, lambda b: b.count(b"discarded\r\n") == 2)
            assert b"ERROR line too long" in out and b"ERROR line held non-printable" in out, out
        finally:
            os.close(fd)
        link = SerialLink(str(link_path), command_timeout_s=3.0)
        try:
            link.open(timeout_s=5)
            assert link.counters() == {"uart_dropped": 0, "uart_rx_dropped": 0,  # the host port reads its pty
                                       "bad_lines": 2,  # the blank line is not a bad one
                                       "bad_frames": 0, "tx_errors": 0, "foreign_frames": 0, "adverts_heard": 0}
            status = link.status()  # AT+STATUS as before: ends with uart_dropped, none of the new keys
            assert list(status)[-2:] == ["settings", "uart_dropped"] and "bad_lines" not in status, status
            link.reboot()
            assert link.counters()["bad_lines"] == 0  # counted since boot
        finally:
            link.close()
