"""``locar serve`` as a process: starts, answers health checks, stops gracefully on SIGTERM and says so."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from pathlib import Path

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

sys.path.insert(0, str(Path(__file__).parents[1]))
from cli_helpers import assert_error_line, run_cli  # noqa: E402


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
        assert f"listening on 127.0.0.1:{port} (1 team, plaintext)" in out
        assert out.splitlines()[-1] == "locar serve: stopped"  # said once the graceful shutdown is over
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


# -- bad addresses and files end in one line on stderr, exit 1 (usage errors: 2), never a traceback -----


@pytest.fixture
def no_start(monkeypatch):
    """Every case below must fail before the server starts (no filter warm-up, no listening forever)."""
    from locar_server.localization import LocalizationServer

    async def start(self):
        raise AssertionError(f"the server started on port {self.port}")

    monkeypatch.setattr(LocalizationServer, "start", start)


SERVE = ["serve", "--allow-anonymous"]


@pytest.mark.parametrize("address, needle", [
    ("bogus", "'bogus' is not HOST:PORT"),
    ("127.0.0.1:99999", "port 99999"),
    ("127.0.0.1", "is not HOST:PORT"),
    (":0", "has no host"),
    ("no-such-host.invalid:50051", "does not resolve"),
])
def test_serve_refuses_bad_addresses(address, needle, no_start, capsys):
    code, err = run_cli(SERVE + ["--address", address], capsys)
    assert_error_line(code, err, address, needle)


def test_serve_refuses_a_port_in_use(no_start, capsys):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        address = f"127.0.0.1:{busy.getsockname()[1]}"
        code, err = run_cli(SERVE + ["--address", address], capsys)
    assert_error_line(code, err, f"cannot listen on {address!r}")


def test_serve_names_unusable_files(tmp_path, no_start, capsys):
    missing = str(tmp_path / "missing.pem")
    text = tmp_path / "text.pem"
    text.write_text("root:x:0:0:root:/root:/bin/bash\n")
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    local = SERVE + ["--address", "127.0.0.1:0"]
    cases = [
        (local + ["--tls-cert", missing, "--tls-key", missing], ["tls_cert", missing]),
        (local + ["--tls-cert", str(text), "--tls-key", str(text)], ["tls_cert", str(text), "not a PEM certificate"]),
        (local + ["--broker", "mqtts://127.0.0.1:1", "--broker-ca", missing], ["--broker-ca", missing]),
        (local + ["--broker", "mqtts://127.0.0.1:1", "--broker-ca", str(text)], ["--broker-ca", str(text), "PEM"]),
        (local + ["--port-file", str(blocker / "port")], ["--port-file", str(blocker / "port")]),
        (local + ["--port-file", str(tmp_path)], ["--port-file", str(tmp_path), "is a directory"]),
    ]
    for argv, needles in cases:
        code, err = run_cli(argv, capsys)
        assert_error_line(code, err, *needles)


def test_serve_names_a_key_that_is_not_the_certificates(tmp_path, no_start, capsys):
    # openssl is a test dependency (scripts/install-test-deps.sh), as in the TLS tests of test_localization.py
    for name in ("a", "b"):
        subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(tmp_path / f"{name}.key"),
                        "-out", str(tmp_path / f"{name}.crt"), "-days", "1", "-subj", "/CN=localhost"],
                       check=True, capture_output=True)
    key = str(tmp_path / "b.key")
    code, err = run_cli(SERVE + ["--address", "127.0.0.1:0", "--tls-cert", str(tmp_path / "a.crt"), "--tls-key", key], capsys)
    assert_error_line(code, err, "tls_key", key)


@pytest.mark.parametrize("option, value", [("--seed", "-1"), ("--workers", "0"), ("--workers", "-3")])
def test_serve_refuses_bad_numbers_at_parsing(option, value, no_start, capsys):
    code, err = run_cli(SERVE + ["--address", "127.0.0.1:0", option, value], capsys)
    assert_error_line(code, err, f"argument {option}", expected=2)


def test_groundtruth_serve_names_a_bad_address_and_bad_files(tmp_path, capsys):
    from gt_helpers import write_tag_map

    text = tmp_path / "text.pem"
    text.write_text("root:x:0:0:root:/root:/bin/bash\n")
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    base = ["groundtruth", "serve", "--tag-map", write_tag_map(tmp_path / "tags.json"), "--db", str(tmp_path / "gt.sqlite"),
            "--allow-anonymous"]
    cases = [
        (base + ["--address", "bogus"], ["'bogus' is not HOST:PORT"]),
        (base + ["--address", "127.0.0.1:70000"], ["port 70000"]),
        (base + ["--address", "127.0.0.1:0", "--tls-cert", str(text), "--tls-key", str(text)], ["tls_cert", str(text)]),
        (base + ["--address", "127.0.0.1:0", "--port-file", str(blocker / "port")], ["--port-file", str(blocker / "port")]),
    ]
    for argv, needles in cases:
        code, err = run_cli(argv, capsys)
        assert_error_line(code, err, *needles)
