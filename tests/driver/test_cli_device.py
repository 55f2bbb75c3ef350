"""``locar device`` end to end against a fake LocAR board on a real pty (conftest.FakeLocarBoard)."""

import json

import pytest

from locar.cli.main import main
from locar.io.recording import read_recording


def test_device_config_sends_the_settings_and_prints_the_status(fake_board, capsys):
    board = fake_board(board_id=4)
    rc = main(["device", "config", str(board.link), "--id", "9", "--rate", "50", "--format", "binary",
               "--timeout", "5000", "--antenna-delay", "16440", "--start"])
    out = capsys.readouterr().out
    assert rc == 0
    assert board.board_id == 9 and board.rate_ms == 50 and board.fmt == 2 and board.timeout_ms == 5000
    assert board.antenna_delay == 16440 and board.ranging
    assert "board 0x0009" in out and "state active" in out and "period 50 ms" in out


def test_device_config_reports_a_board_error_as_exit_1(fake_board, capsys):
    board = fake_board()
    rc = main(["device", "config", str(board.link), "--panid", "0x1234"])  # the fake has no AT+PANID
    assert rc == 1
    assert "AT+PANID 4660" in capsys.readouterr().err


def test_device_ranges_prints_a_table_and_records(fake_board, tmp_path, capsys):
    board = fake_board(board_id=7, peers={3: 2.5})
    rc = main(["device", "ranges", str(board.link), "--duration", "0.8", "--interval", "0.3", "--record", str(tmp_path / "rec")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "AT+STARTUWB" in board.commands and "AT+STOPUWB" in board.commands
    assert "0x0007" in out and "0x0003" in out and "2.500" in out
    rec = read_recording(tmp_path / "rec")
    assert len(rec.ranges) >= 5 and set(rec.ranges.range_m.tolist()) == {2.5}
    # odd peers: exchanges the board initiated (the fake's rule)
    assert set(rec.ranges.initiator.tolist()) == {"0x0007"} and set(rec.ranges.responder.tolist()) == {"0x0003"}
    assert sorted(rec.node_ids) == ["0x0003", "0x0007"] and "t0_unix" in rec.meta
    assert f"wrote {len(rec.ranges)} ranges" in out


def test_device_list_json_without_boards_or_adapter(capsys):
    assert main(["device", "list", "--no-ble", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["devices"] == [] or all(d["kind"] == "serial" for d in data["devices"])


def test_device_ranges_from_a_stock_pans_board(fake_pans_board, capsys):
    board = fake_pans_board(distances=[(0x0C1D, 4.321, 90)])
    rc = main(["device", "ranges", str(board.link), "--backend", "pans", "--own-id", "0xBEEF", "--duration", "0.6"])
    out = capsys.readouterr().out
    assert rc == 0 and board.requests >= 3
    assert "0xBEEF" in out and "0x0C1D" in out and "4.321" in out


def test_serial_link_can_be_closed_and_opened_again(fake_board):
    from locar.driver.serial_link import SerialLink

    board = fake_board(board_id=3)
    link = SerialLink(str(board.link), command_timeout_s=1.0)
    for _ in range(2):  # closing our end of the pty and reopening it
        link.open(timeout_s=2)
        assert link.get_id() == 3
        link.close()
        assert not link.connected


def test_monitor_rate_uses_the_board_clock_and_survives_a_reboot():
    from locar.driver.base import RangeReading
    from locar.driver.monitor import RangeMonitor

    monitor = RangeMonitor()
    for k in range(11):  # a backlog: 10 Hz on the board, all read at one host instant
        monitor.add(RangeReading(100.0, "a", "b", 2.0 + 0.01 * k, board_time_s=5.0 + 0.1 * k, rssi_dbm=-60.0))
    (row,) = monitor.rows()
    assert row["rate_hz"] == pytest.approx(10.0) and row["count"] == 11 and row["last_m"] == pytest.approx(2.1)
    for k in range(3):  # after a reboot the board clock restarts: the rate restarts with it
        monitor.add(RangeReading(101.0 + k, "a", "b", 2.0, board_time_s=0.5 * k))
    assert monitor.rows()[0]["rate_hz"] == pytest.approx(2.0)
    assert "a" in monitor.format_table() and "-60" in monitor.format_table()


def test_device_ranges_replays_a_recording_spec(tmp_path, capsys):
    import numpy as np

    from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
    from locar.io.recording import write_recording

    t = np.arange(5) * 0.1
    ranges = RangeTable(t, np.array(["a"] * 5, dtype=object), np.array(["b"] * 5, dtype=object), np.full(5, 3.25))
    write_recording(Recording("r", (NodeInfo("a", "static"), NodeInfo("b", "static")), PoseTable.empty(), ranges, PoseTable.empty()), tmp_path / "rec")
    assert main(["device", "ranges", f"replay:{tmp_path / 'rec'}#a", "--duration", "0.8", "--record", str(tmp_path / "copy")]) == 0
    copy = read_recording(tmp_path / "copy")
    assert copy.ranges.range_m.tolist() == [3.25] * 5 and "3.250" in capsys.readouterr().out


def test_device_ranges_publishes_renamed_ranges_on_mqtt(fake_board, mosquitto_broker, capsys):
    import threading

    from locar.transport.mqtt import MqttTransport
    from locar.transport.topics import subscription

    board = fake_board(board_id=7, peers={3: 2.5})
    got, lock = [], threading.Lock()

    def on_message(message):
        with lock:
            got.append(message)

    listener = MqttTransport(mosquitto_broker.url, on_message=on_message).connect()
    try:
        listener.subscribe(subscription("team-a", "range"), 0)
        rc = main(["device", "ranges", str(board.link), "--duration", "0.8", "--mqtt", mosquitto_broker.url,
                   "--team", "team-a", "--rename", "0x0007=alice", "--rename", "3=bob"])
        import time

        time.sleep(0.3)
    finally:
        listener.close()
    assert rc == 0
    with lock:
        messages = list(got)
    assert len(messages) >= 5
    assert {m.node for m in messages} == {"alice"}
    assert {(m.envelope.range.initiator_id, m.envelope.range.responder_id, m.envelope.range.distance_m) for m in messages} == {("alice", "bob", 2.5)}
    assert [m.envelope.sequence for m in messages] == sorted(m.envelope.sequence for m in messages)
    assert "published" in capsys.readouterr().out


def test_device_ranges_rejects_mqtt_without_team_and_bad_renames(capsys):
    assert main(["device", "ranges", "/dev/null", "--mqtt", "mqtt://127.0.0.1:1", "--duration", "0.1"]) == 1
    assert "--team" in capsys.readouterr().err
    assert main(["device", "ranges", "/dev/null", "--rename", "alice", "--duration", "0.1"]) == 1
    assert "BOARD=NODE" in capsys.readouterr().err
