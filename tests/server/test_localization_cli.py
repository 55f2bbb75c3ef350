"""``locar serve`` as a process: starts, answers health checks, stops gracefully on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc


def test_locar_serve_process_health_and_sigterm(tmp_path):
    port_file = tmp_path / "port"
    config = tmp_path / "serve.toml"
    config.write_text('[server]\nestimate_rate_hz = 5.0\n[teams]\nteam-a = "token-a"\n')
    proc = subprocess.Popen(
        [sys.executable, "-m", "locar", "serve", "--config", str(config), "--address", "127.0.0.1:0", "--port-file", str(port_file)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 120  # start includes the filter warm-up (numba JIT on a cold cache)
        while not port_file.exists() or not port_file.read_text().strip():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        port = int(port_file.read_text())
        with grpc.insecure_channel(f"127.0.0.1:{port}") as channel:
            reply = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(service=""), timeout=5)
            assert reply.status == health_pb2.HealthCheckResponse.SERVING
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert f"listening on 127.0.0.1:{port}" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_locar_serve_refuses_to_start_without_tokens():
    proc = subprocess.run([sys.executable, "-m", "locar", "serve", "--address", "127.0.0.1:0"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1 and "--token" in proc.stderr


def test_token_options_group_by_team_and_refuse_malformed_pairs():
    from locar.cli.serve import team_tokens
    from locar.errors import ConfigError

    assert team_tokens(["alpha=a1", "beta=b1", "alpha=a2"]) == {"alpha": ("a1", "a2"), "beta": ("b1",)}
    assert team_tokens([]) == {}
    for bad in ("alpha", "=tok", "alpha=", ""):
        with pytest.raises(ConfigError, match="TEAM=TOKEN"):
            team_tokens([bad])
