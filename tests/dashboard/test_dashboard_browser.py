"""End to end: MQTT -> dashboard server -> the page in headless Chromium (Debian's chromium, driven
by Playwright with its executable path: no browser download). Saves a screenshot as a test artifact
in test-artifacts/dashboard.png."""

from __future__ import annotations

import asyncio
import os
import shutil
import threading
import time
from pathlib import Path

import pytest

from locar.transport.mqtt import MqttTransport
from locar.v1 import envelope_pb2, types_pb2
from locar_server.dashboard.feed import subscribe_dashboard
from locar_server.dashboard.state import DashboardState
from locar_server.dashboard.web import DashboardServer

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def _require_browser():
    if CHROMIUM is None:
        message = "Debian's chromium is not installed (scripts/install-test-deps.sh installs it)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return pytest.importorskip("playwright.sync_api")


def _estimate(display, target, t, x, z, converged=True):
    return envelope_pb2.Envelope(team_id="t1", estimate=types_pb2.PeerEstimate(
        display_id=display, target_id=target, time_s=t, position_m=types_pb2.Vec3(x=x, y=1.3, z=z),
        position_covariance_m2=[0.09, 0, 0, 0, 0.09, 0, 0, 0, 0.09], converged=converged))


def _vio(node, t, x, z):
    return envelope_pb2.Envelope(team_id="t1", vio=types_pb2.VioSample(
        node_id=node, time_s=t, position_m=types_pb2.Vec3(x=x, y=1.3, z=z), orientation=types_pb2.Quaternion(w=1)))


class _ServerThread:
    def __init__(self, state):
        self.loop = asyncio.new_event_loop()
        self.server = DashboardServer(state, push_hz=10)
        self.port = None
        ready = threading.Event()

        def run():
            asyncio.set_event_loop(self.loop)
            self.port = self.loop.run_until_complete(self.server.start("127.0.0.1", 0))
            ready.set()
            self.loop.run_forever()

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        ready.wait(5)

    def stop(self):
        asyncio.run_coroutine_threadsafe(self.server.stop(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_dashboard_page_shows_the_team_and_updates_live(mosquitto_broker):
    sync_api = _require_browser()
    state = DashboardState("t1")
    feed = subscribe_dashboard(state, mosquitto_broker.url)
    phone = MqttTransport(mosquitto_broker.url).connect()
    server = _ServerThread(state)
    try:
        for k in range(30):
            phone.publish("t1", "alice", "vio", _vio("alice", k / 10, 0.0, 0.0))
            phone.publish("t1", "bob", "vio", _vio("bob", k / 10, 3.0, 1.0))
        phone.publish("t1", "alice", "estimate", _estimate("alice", "bob", 3.0, 3.2, 1.1))
        phone.publish("t1", "alice", "estimate", _estimate("alice", "carol", 3.0, -5.0, 4.0, converged=False))
        assert _wait(lambda: len(state.snapshot("alice")["positions"]) == 3), state.snapshot("alice")

        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(f"http://127.0.0.1:{server.port}/?display=alice")
            page.wait_for_function("document.querySelector('#floors').dataset.positions !== undefined", timeout=10_000)
            assert page.text_content("#team") == "t1"
            rows = page.eval_on_selector_all("#nodes tbody tr", "rows => rows.map(r => r.dataset.node)")
            assert set(rows) == {"alice", "bob", "carol"}
            users = page.eval_on_selector("canvas", "c => c.dataset.users").split(",")
            assert set(users) == {"alice", "bob", "carol"}
            assert "bob@3.20,1.10" in page.get_attribute("#floors", "data-positions")

            # a new estimate arrives over MQTT: the page follows without reloading
            phone.publish("t1", "alice", "estimate", _estimate("alice", "bob", 4.0, 6.5, -2.25))
            page.wait_for_function("document.querySelector('#floors').dataset.positions.includes('bob@6.50,-2.25')", timeout=10_000)
            # the ground-truth server announces a round on its retained round topic
            gt_server = MqttTransport(mosquitto_broker.url).connect()
            gt_server.publish("t1", "groundtruth", "round", envelope_pb2.Envelope(check_in_round=types_pb2.CheckInRound(
                round_id="r7", team_id="t1", state=types_pb2.ROUND_STATE_OPEN, instruction="go to the nearest tag",
                node_statuses=[types_pb2.NodeCheckInStatus(node_id="alice", status=types_pb2.CHECK_IN_STATUS_ACCEPTED),
                               types_pb2.NodeCheckInStatus(node_id="bob", status=types_pb2.CHECK_IN_STATUS_PENDING)])), retain=True)
            page.wait_for_function("document.querySelector('#round').dataset.state === 'open'", timeout=10_000)
            assert "1/2 checked in" in page.text_content("#round")
            gt_server.close()
            # a sample stamped 1e9 s ahead (a broken clock) is dropped and counted, and the page says so;
            # the team's "now" stays: alice's last VIO is still as old as it was
            assert page.text_content("#dropped") == ""
            phone.publish("t1", "bob", "vio", _vio("bob", 1e9, 9.0, 9.0))
            page.wait_for_function("document.querySelector('#dropped').textContent.includes('1 stamped far ahead')", timeout=10_000)
            assert state.snapshot("alice")["time_s"] == pytest.approx(4.0)
            assert page.text_content("#conn") == "live"
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "dashboard.png"), full_page=True)
            browser.close()
        assert (ARTIFACTS / "dashboard.png").stat().st_size > 1000
    finally:
        server.stop()
        phone.close()
        feed.close()
