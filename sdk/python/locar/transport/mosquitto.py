"""Run a private mosquitto broker on a loopback port (tests, benchmarks, local development).

The broker is a real ``mosquitto`` process with a generated configuration: one listener on
``127.0.0.1:<free port>``, no persistence, and either anonymous access or a password file (username =
team id, password = team token) with an ACL that confines every team to ``locar/v1/<team>/#``. This is
the same isolation a production broker should enforce (see docs/servers.md); it is not a mock.
"""

from __future__ import annotations

import getpass
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from locar.errors import TransportError

log = logging.getLogger(__name__)

MOSQUITTO_CANDIDATES = ("/usr/sbin/mosquitto", "/usr/bin/mosquitto", "/usr/local/sbin/mosquitto")


def find_mosquitto() -> str | None:
    """Path of the mosquitto binary, or None when it is not installed."""
    for candidate in MOSQUITTO_CANDIDATES:
        if os.access(candidate, os.X_OK):
            return candidate
    return shutil.which("mosquitto")


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the kernel picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class MosquittoBroker:
    """A mosquitto process owned by this object: ``start()``, ``stop()``, ``restart()`` (same port).

    ``users`` maps username -> password; when given, anonymous clients are refused and the ACL
    limits user ``u`` to topics ``locar/v1/u/#`` (plus ``admin_users``, who may use every topic).
    ``url`` is ``mqtt://127.0.0.1:<port>``.
    """

    def __init__(
        self,
        *,
        users: dict[str, str] | None = None,
        admin_users: tuple[str, ...] = (),
        port: int | None = None,
        workdir: str | Path | None = None,
        binary: str | None = None,
    ) -> None:
        self.binary = binary or find_mosquitto()
        if self.binary is None:
            raise TransportError("mosquitto is not installed (apt-get install mosquitto)")
        self.host = "127.0.0.1"
        self.port = port or free_loopback_port()
        self.users = dict(users or {})
        self.admin_users = tuple(admin_users)
        self._own_workdir = workdir is None
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix="locar-mosquitto-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = self.workdir / "mosquitto.log"
        self._process: subprocess.Popen[bytes] | None = None
        self._log_file = None
        self.config_path = self._write_config()

    @property
    def url(self) -> str:
        return f"mqtt://{self.host}:{self.port}"

    def _write_config(self) -> Path:
        lines = [
            f"listener {self.port} {self.host}",
            "persistence false",
            "log_dest stderr",
            "log_type error",
            "log_type warning",
            "log_type notice",
            "max_keepalive 120",
        ]
        if os.geteuid() == 0:
            # As root mosquitto switches to user "mosquitto", which cannot read our temporary files.
            lines.append(f"user {getpass.getuser()}")
        if self.users:
            passwd = self.workdir / "passwd"
            passwd.write_text("")
            tool = shutil.which("mosquitto_passwd")
            if tool is None:
                raise TransportError("mosquitto_passwd is not installed (apt-get install mosquitto)")
            for username, password in self.users.items():
                subprocess.run([tool, "-b", str(passwd), username, password], check=True, capture_output=True)
            acl = self.workdir / "acl"
            acl_lines = ["pattern readwrite locar/v1/%u/#"]
            for admin in self.admin_users:
                acl_lines += [f"user {admin}", "topic readwrite #"]
            acl.write_text("\n".join(acl_lines) + "\n")
            lines += ["allow_anonymous false", f"password_file {passwd}", f"acl_file {acl}"]
        else:
            lines.append("allow_anonymous true")
        path = self.workdir / "mosquitto.conf"
        path.write_text("\n".join(lines) + "\n")
        return path

    def start(self, timeout_s: float = 10.0) -> "MosquittoBroker":
        """Start the broker and wait until it accepts TCP connections."""
        if self._process is not None and self._process.poll() is None:
            return self
        self._log_file = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        self._process = subprocess.Popen(
            [self.binary, "-c", str(self.config_path)],
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                raise TransportError(f"mosquitto exited with {self._process.returncode}: {self.log_text()[-2000:]}")
            try:
                with socket.create_connection((self.host, self.port), timeout=0.2):
                    log.debug("mosquitto up on %s", self.url)
                    return self
            except OSError:
                time.sleep(0.02)
        self.stop()
        raise TransportError(f"mosquitto did not accept connections on {self.url} within {timeout_s} s")

    def stop(self) -> None:
        """Stop the broker (SIGTERM, then SIGKILL after 5 s)."""
        proc, self._process = self._process, None
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

    def restart(self) -> None:
        """Stop and start on the same port (clients see a dropped connection, then a new broker)."""
        self.stop()
        self.start()

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def close(self) -> None:
        self.stop()
        if self._own_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> "MosquittoBroker":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
