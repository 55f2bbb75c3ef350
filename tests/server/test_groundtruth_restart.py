"""A ground-truth server killed with SIGKILL loses no acknowledged check-in (real subprocess)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import pytest

from gt_helpers import Client, camera_pose_facing, corners_check_in, write_tag_map
from locar.v1 import types_pb2

REPO = Path(__file__).resolve().parents[2]


def _start(tmp_path: Path, tag_map: str, db: Path, name: str, *extra: str) -> tuple[subprocess.Popen, int]:
    port_file = tmp_path / f"{name}.port"
    log = open(tmp_path / f"{name}.log", "wb")  # noqa: SIM115 - kept open for the child's lifetime
    proc = subprocess.Popen(
        [sys.executable, "-m", "locar", "groundtruth", "serve", "--tag-map", tag_map, "--db", str(db),
         "--address", "127.0.0.1:0", "--token", "alpha=alpha-token", "--port-file", str(port_file), *extra],
        stdout=log, stderr=subprocess.STDOUT, cwd=REPO, start_new_session=True,
    )
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        if port_file.exists():
            return proc, int(port_file.read_text())
        if proc.poll() is not None:
            pytest.fail(f"server exited: {(tmp_path / f'{name}.log').read_text()}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("server did not start within 30 s")


def test_sigkill_loses_no_acknowledged_check_in(tmp_path):
    tag_map = write_tag_map(tmp_path / "tags.json")
    db = tmp_path / "gt.sqlite"
    proc, port = _start(tmp_path, tag_map, db, "first")
    acknowledged: list[float] = []
    position, rotation = camera_pose_facing(1)
    try:
        client = Client(port)
        opened = client.open_round(duration_s=600.0, node_ids=["phone-a", "phone-b"])
        assert client.check_in(corners_check_in("phone-a", 1.0, 1, position, rotation)).round_id == opened.round_id
        acknowledged.append(1.0)
        stop = threading.Event()

        def hammer(node: str, offset: float) -> None:
            k = 0
            while not stop.is_set():
                t = 10.0 + offset + k
                try:
                    response = client.check_in(corners_check_in(node, t, 1, position, rotation), timeout=5.0)
                except grpc.RpcError:
                    return  # the server died under us: this one was never acknowledged
                assert response.status == types_pb2.CHECK_IN_STATUS_ACCEPTED
                acknowledged.append(t)
                k += 1

        # Two concurrent senders, so the kill lands while check-ins are in flight.
        senders = [threading.Thread(target=hammer, args=("phone-c", 0.0)), threading.Thread(target=hammer, args=("phone-d", 0.5))]
        for s in senders:
            s.start()
        deadline = time.monotonic() + 20.0
        while len(acknowledged) < 40 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        stop.set()
        for s in senders:
            s.join(timeout=10)
        client.close()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert len(acknowledged) >= 40

    conn = sqlite3.connect(db)
    stored = {row[0] for row in conn.execute("SELECT time_s FROM check_ins")}
    conn.close()
    missing = sorted(set(acknowledged) - stored)
    assert not missing, f"acknowledged but lost: {missing}"

    # The restarted server knows the open round and who already checked in, and carries on.
    proc, port = _start(tmp_path, tag_map, db, "second")
    try:
        client = Client(port)
        state = client.get_round(opened.round_id)
        assert state.state == types_pb2.ROUND_STATE_OPEN
        statuses = {s.node_id: s.status for s in state.node_statuses}
        assert statuses == {"phone-a": types_pb2.CHECK_IN_STATUS_ACCEPTED, "phone-b": types_pb2.CHECK_IN_STATUS_PENDING}
        response = client.check_in(corners_check_in("phone-b", 500.0, 1, position, rotation))
        assert response.round_id == opened.round_id
        assert client.get_round(opened.round_id).close_reason == "complete"
        client.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0
    assert (tmp_path / "second.log").read_text().splitlines()[-1] == "locar groundtruth: stopped"


def _stored(db: Path) -> list[float]:
    conn = sqlite3.connect(db)
    try:
        return sorted(row[0] for row in conn.execute("SELECT time_s FROM check_ins"))
    finally:
        conn.close()


BACKLOG = 300


def test_sigkill_loses_no_check_in_sent_over_mqtt(tmp_path, mosquitto_broker):
    import paho.mqtt.client as paho
    from paho.mqtt.enums import CallbackAPIVersion

    from locar.v1 import envelope_pb2

    tag_map = write_tag_map(tmp_path / "tags.json")
    db = tmp_path / "gt.sqlite"
    position, rotation = camera_pose_facing(1)
    device = paho.Client(CallbackAPIVersion.VERSION2, client_id="phone-a")
    device.connect(mosquitto_broker.host, mosquitto_broker.port)
    device.loop_start()
    proc, _port = _start(tmp_path, tag_map, db, "first", "--broker", mosquitto_broker.url)
    sent: list[float] = []
    try:
        infos = []
        # Enough check-ins that the server is still working through them when it is killed, on a fast
        # machine too (80 were all stored before the kill on one).
        for k in range(BACKLOG):
            t = 100.0 + k
            payload = envelope_pb2.Envelope(check_in=corners_check_in("phone-a", t, 1, position, rotation)).SerializeToString()
            infos.append(device.publish("locar/v1/alpha/phone-a/checkin", payload, qos=1))
            sent.append(t)
        for info in infos:
            info.wait_for_publish(5.0)  # the broker has acknowledged every one to the phone
        # Kill the server while it works through the backlog: delivered but uncommitted check-ins
        # must come back from the broker.
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and len(_stored(db)) < 1:
            time.sleep(0.002)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert len(_stored(db)) < len(sent)
    proc, _port = _start(tmp_path, tag_map, db, "second", "--broker", mosquitto_broker.url)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and len(_stored(db)) < len(sent):
            time.sleep(0.1)
        assert _stored(db) == sent  # every one, exactly once
    finally:
        device.loop_stop()
        device.disconnect()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
