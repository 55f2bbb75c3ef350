"""`locar convert` between a recording directory and a .pblog log, through the real CLI entry point."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from locar.cli.main import main
from locar.io.model import NodeInfo, PoseTable, RangeTable, Recording
from locar.io.recording import read_recording, recording_differences, write_recording


def make_dir(tmp_path):
    vio = PoseTable(np.array([0.0, 0.0, 0.1]), np.array(["a", "b", "a"], dtype=object),
                    np.arange(9.0).reshape(3, 3), np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    ranges = RangeTable(np.array([0.05]), np.array(["a"], dtype=object), np.array(["b"], dtype=object),
                        np.array([1.5]), {"rssi_dbm": np.array([-80.0])})
    rec = Recording("cli", (NodeInfo("a"), NodeInfo("b"), NodeInfo("bc", "beacon", (1.0, 2.0, 3.0))), vio, ranges,
                    PoseTable.empty(), meta={"seed": 1})
    return write_recording(rec, tmp_path / "rec")


def test_convert_directory_to_log_and_back(tmp_path, capsys):
    src = make_dir(tmp_path)
    log = tmp_path / "rec.pblog"
    assert main(["convert", str(src), str(log)]) == 0
    assert "messages" in capsys.readouterr().out
    back = tmp_path / "back"
    assert main(["convert", str(log), str(back), "--up-axis", "z"]) == 0
    again = read_recording(back)
    assert recording_differences(read_recording(src), again) == ["source_up_axis: 'y' != 'z'"]


def test_convert_error_exits_1_with_message(tmp_path):
    src = make_dir(tmp_path)
    (src / "vio.csv").write_text("t,node\n")
    result = subprocess.run(
        [sys.executable, "-m", "locar", "convert", str(src), str(tmp_path / "x.pblog")],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 1
    assert "vio.csv:1" in result.stderr and "missing column" in result.stderr


def test_convert_refuses_same_form(tmp_path, capsys):
    src = make_dir(tmp_path)
    assert main(["convert", str(src), str(tmp_path / "other")]) == 1
    assert ".pblog" in capsys.readouterr().err
