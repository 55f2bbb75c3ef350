"""Antenna-delay calibration: known biases recovered, calibrated boards left alone, shared data improved."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHORTBAG, TEST1, need
from synthetic_recordings import make_recording, true_pair_error_rms

from locar.datasets.calibration import (
    METRES_PER_DW_UNIT,
    apply_calibration,
    calibrate_from_geometry,
    calibrate_with_groundtruth,
    metres_to_dw_units,
    write_to_boards,
)
from locar.datasets.range_tables import pairs_from_recording
from locar.errors import CommandError, DatasetError

NODES = [f"u{k}" for k in range(8)]


def biases(rng, mean=0.2, spread=0.1):
    return {n: float(rng.normal(mean, spread)) for n in NODES}


def test_dw1000_units():
    assert METRES_PER_DW_UNIT == pytest.approx(0.004691, abs=1e-6)
    assert metres_to_dw_units(0.15) == 32
    assert metres_to_dw_units(-0.5) == -107


def test_groundtruth_calibration_recovers_node_biases():
    rng = np.random.default_rng(0)
    b = biases(rng)
    rec = make_recording(rng, b, moving=("u1", "u2"), duration_s=10.0, sigma=0.05)
    cal = calibrate_with_groundtruth(pairs_from_recording(rec))
    # Pairs are judged by their lower quartile (NLOS only adds distance): with N(0, 0.05) noise each
    # board comes out 0.674 * 0.05 / 2 low, by design.
    for n in NODES:
        assert cal.node_bias_m[n] == pytest.approx(b[n] - 0.674 * 0.05 / 2, abs=0.01)
    assert cal.rms_after_m < 0.01 < cal.rms_before_m
    exact = calibrate_with_groundtruth(pairs_from_recording(make_recording(rng, b, duration_s=10.0, sigma=0.0)))
    for n in NODES:
        assert exact.node_bias_m[n] == pytest.approx(b[n], abs=0.002)
    assert cal.notes == []


def test_groundtruth_single_pair_is_split_and_flagged():
    rng = np.random.default_rng(1)
    rec = make_recording(rng, {"a": 0.1, "b": 0.3}, duration_s=5.0, sigma=0.0)
    cal = calibrate_with_groundtruth(pairs_from_recording(rec))
    assert cal.node_bias_m["a"] == pytest.approx(0.2, abs=0.01)
    assert cal.pair_bias("a", "b") == pytest.approx(0.4, abs=0.01)
    assert "bipartite" in cal.notes[0]


def test_geometry_calibration_static_nodes_improves_true_pair_errors():
    rng = np.random.default_rng(2)
    rec = make_recording(rng, biases(rng), duration_s=10.0, pair_systematic=0.03)
    cal = calibrate_from_geometry(rec)
    before = true_pair_error_rms(rec)
    after = true_pair_error_rms(rec, cal)
    assert after < 0.35 * before
    assert "reflection" in cal.notes[0]


def test_geometry_calibration_uses_moving_nodes_vio():
    rng = np.random.default_rng(3)
    b = biases(rng)
    rec = make_recording(rng, b, moving=("u0", "u5"), duration_s=30.0, pair_systematic=0.03)
    cal = calibrate_from_geometry(rec)
    assert set(cal.node_bias_m) == set(NODES)
    assert cal.excluded == {}
    assert true_pair_error_rms(rec, cal) < 0.35 * true_pair_error_rms(rec)
    static_only = calibrate_from_geometry(rec, use_moving=False)
    assert set(static_only.excluded) == {"u0", "u5"}


@pytest.mark.parametrize("seed", range(4))
def test_calibrated_boards_are_not_made_worse(seed):
    # Boards already calibrated (zero bias), only per-pair multipath constants: calibration must not hurt.
    rng = np.random.default_rng(100 + seed)
    moving = ("u3",) if seed % 2 else ("u3", "u5")
    rec = make_recording(rng, {n: 0.0 for n in NODES}, moving=moving, duration_s=10.0, pair_systematic=0.05)
    for cal in (calibrate_from_geometry(rec), calibrate_with_groundtruth(pairs_from_recording(rec))):
        assert true_pair_error_rms(rec, cal) <= true_pair_error_rms(rec) + 0.01
        assert max(abs(v) for v in cal.node_bias_m.values()) < 0.1


def test_geometry_needs_three_static_nodes():
    rng = np.random.default_rng(4)
    rec = make_recording(rng, {"a": 0.1, "b": 0.1, "c": 0.1}, moving=("a", "b"), duration_s=5.0)
    with pytest.raises(DatasetError, match="at least 3 static nodes"):
        calibrate_from_geometry(rec)


def test_apply_calibration_subtracts_pair_bias():
    rng = np.random.default_rng(5)
    b = biases(rng)
    rec = make_recording(rng, b, duration_s=5.0, sigma=0.0)
    cal = calibrate_with_groundtruth(pairs_from_recording(rec))
    fixed = apply_calibration(rec.ranges, cal)
    from dataclasses import replace

    err = pairs_from_recording(replace(rec, ranges=fixed)).error_m
    assert np.max(np.abs(err)) < 0.01


class FirmwareStandIn:
    """Answers like the LocAR firmware's AT+CALIBRATE (firmware/core/src/node.c); stands in for the serial
    port, the hardware boundary that cannot exist in a test."""

    def __init__(self, value=16436):
        self.value = value
        self.lines = []

    def __call__(self, port, line):
        self.lines.append((port, line))
        if line == "AT+CALIBRATE":
            return f"+CALIBRATE:{self.value}\r\nOK\r\n"
        arg = int(line.split()[1])
        if not 0 <= arg <= 65535:
            return "ERROR antenna delay 0..65535 DW1000 time units\r\n"
        self.value = arg
        return "OK\r\n"


def test_write_to_boards_adds_the_increment():
    rng = np.random.default_rng(6)
    rec = make_recording(rng, {"a": 0.15, "b": 0.25, "c": 0.05}, duration_s=5.0, sigma=0.0)
    cal = calibrate_with_groundtruth(pairs_from_recording(rec))
    board = FirmwareStandIn()
    written = write_to_boards(cal, {"b": "/dev/ttyACM1"}, send=board)
    assert written == {"b": 16436 + metres_to_dw_units(cal.node_bias_m["b"])}
    assert board.value == written["b"] and board.lines[-1] == ("/dev/ttyACM1", f"AT+CALIBRATE {written['b']}")
    with pytest.raises(CommandError):
        write_to_boards(cal, {"a": "/dev/x"}, send=lambda port, line: "ERROR busy\r\n")


def test_write_to_boards_over_the_serial_driver_on_a_pty(tmp_path):
    """Through the real SerialLink on a real pseudo-terminal; the board side is a stand-in answering the
    three commands involved exactly like firmware/core/src/node.c (tests/test_node.c pins the replies)."""
    import os
    import threading
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    state = {"delay": 16436, "lines": []}
    stop = threading.Event()

    def board():
        buf = b""
        while not stop.is_set():
            try:
                chunk = os.read(master, 256)
            except OSError:
                return
            buf += chunk
            while b"\n" in buf or b"\r" in buf:
                cut = min(i for i in (buf.find(b"\r"), buf.find(b"\n")) if i >= 0)
                line, buf = buf[:cut].decode().strip(), buf[cut + 1:]
                if not line:
                    continue
                state["lines"].append(line)
                if line == "AT+ID":
                    os.write(master, b"+ID:7\r\nOK\r\n")
                elif line == "AT+CALIBRATE":
                    os.write(master, f"+CALIBRATE:{state['delay']}\r\nOK\r\n".encode())
                elif line.startswith("AT+CALIBRATE "):
                    state["delay"] = int(line.split()[1])
                    os.write(master, b"OK\r\n")
                else:
                    os.write(master, b"ERROR unknown command\r\n")

    thread = threading.Thread(target=board, daemon=True)
    thread.start()
    try:
        rng = np.random.default_rng(7)
        rec = make_recording(rng, {"a": 0.15, "b": 0.25, "c": 0.05}, duration_s=5.0, sigma=0.0)
        cal = calibrate_with_groundtruth(pairs_from_recording(rec))
        written = write_to_boards(cal, {"b": port})
        assert written == {"b": 16436 + metres_to_dw_units(cal.node_bias_m["b"])}
        assert state["delay"] == written["b"]
        assert "AT+CALIBRATE" in state["lines"] and f"AT+CALIBRATE {written['b']}" in state["lines"]
    finally:
        stop.set()
        os.close(slave)
        os.close(master)


def test_cli_calibrate_on_a_recording(tmp_path, capsys):
    from locar.cli.main import main
    from locar.io.recording import read_recording, write_recording

    rng = np.random.default_rng(8)
    b = biases(rng)
    write_recording(make_recording(rng, b, moving=("u2",), duration_s=10.0), tmp_path / "rec")
    assert main(["calibrate", str(tmp_path / "rec"), "--out", str(tmp_path / "cal.toml"),
                 "--apply-to", str(tmp_path / "fixed")]) == 0
    out = capsys.readouterr().out
    assert "DW1000 units" in out and "u2" in out
    fixed = read_recording(tmp_path / "fixed")
    assert true_pair_error_rms(fixed) < 0.35 * true_pair_error_rms(read_recording(tmp_path / "rec"))
    assert main(["calibrate", str(tmp_path / "rec"), "--with-groundtruth", "--json", str(tmp_path / "c.json")]) == 0


# ---- the shared bags -----------------------------------------------------------------------------

def test_real_sequences_calibration_gain():
    from locar.datasets.tiers import import_tiers_bag

    for path, kw in ((TEST1, {"synthesize_vio_preset": "arkit-typical"}), (SHORTBAG, {})):
        rec = import_tiers_bag(need(path), **kw)
        gt = calibrate_with_groundtruth(pairs_from_recording(rec))
        geo = calibrate_from_geometry(rec)
        before = true_pair_error_rms(rec)
        assert 0.3 < before < 0.5  # the README's +0.19..+0.53 m per-pair biases
        assert true_pair_error_rms(rec, gt) < 0.4 * before
        if path == SHORTBAG:  # two robots drive: their odometry pins the layout, the biases follow
            assert true_pair_error_rms(rec, geo) < 0.4 * before
        else:
            # All robots parked: a common bias is hard to tell from the layout's scale. Whatever the
            # significance test decides (it depends on the synthesized VIO), it must not make things worse.
            assert true_pair_error_rms(rec, geo) <= before
            static = calibrate_from_geometry(rec, use_moving=False)
            assert "not significant" in static.notes[-1]
            assert all(v == 0.0 for v in static.node_bias_m.values())


def test_uncalibrated_scenario_loads():
    from pathlib import Path

    from locar.sim import load_scenario

    sc = load_scenario(Path(__file__).parent / "scenarios" / "collab-1user-5tags-uncalibrated.toml")
    assert sc.uwb.antenna_delay_mean_m == 0.25 and sc.uwb.antenna_delay_std_m == 0.10
