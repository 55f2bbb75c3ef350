"""Listening for both servers: the address check, the TLS files and the bind itself, each failure a
:class:`~locar.errors.ConfigError` naming the address or the file (``locar serve`` and
``locar groundtruth serve`` print it as one line).

grpcio >= 1.60 raises ``RuntimeError("Failed to bind ...")`` instead of returning port 0, and gives no
reason (bad host, port in use, unusable TLS files); so the address and the files are checked here
first, with Python's ``ssl`` module, and a remaining failure names the address.
"""

from __future__ import annotations

import socket
import ssl
from pathlib import Path

import grpc

from locar.errors import ConfigError

_UNIX = ("unix:", "unix-abstract:")


def check_listen_address(address: str, *, key: str = "address") -> None:
    """``HOST:PORT`` with a port in 0..65535 (0 = any free port); ``[::]:PORT`` and ``unix:PATH`` too."""
    if address.startswith(_UNIX):
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(key, f"{address!r} is not HOST:PORT (e.g. 127.0.0.1:50051, 0.0.0.0:50051; port 0 = any free port)")
    if not 0 <= int(port) <= 65535:
        raise ConfigError(key, f"port {port} of {address!r} is outside 0..65535")
    if not host:
        raise ConfigError(key, f"{address!r} has no host; e.g. 0.0.0.0:{port} (all interfaces) or 127.0.0.1:{port}")


def _read(path: str, key: str) -> bytes:
    p = Path(path)
    if p.is_dir():
        raise ConfigError(key, f"{path} is a directory; give a PEM file")
    try:
        return p.read_bytes()
    except OSError as err:
        raise ConfigError(key, f"cannot read {path}: {err.strerror or err}") from err


def server_credentials(cert: str, key: str, client_ca: str | None = None, *,
                       keys: tuple[str, str, str] = ("tls_cert", "tls_key", "tls_client_ca")) -> grpc.ServerCredentials:
    """TLS credentials from PEM files, each checked (readable, PEM, key matching the certificate) so that
    a bad file is named instead of failing the bind. ``keys`` name the files in the errors."""
    cert_pem, key_pem = _read(cert, keys[0]), _read(key, keys[1])
    ca_pem = _read(client_ca, keys[2]) if client_ca else None
    try:
        ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT).load_verify_locations(cafile=cert)
    except (ssl.SSLError, ValueError) as err:
        raise ConfigError(keys[0], f"{cert} is not a PEM certificate ({err})") from err
    try:
        ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(cert, key, password=lambda: b"")
    except (ssl.SSLError, ValueError) as err:
        raise ConfigError(keys[1], f"{key} is not an unencrypted PEM private key of the certificate {cert} ({err})") from err
    if client_ca:
        try:
            ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT).load_verify_locations(cafile=client_ca)
        except (ssl.SSLError, ValueError) as err:
            raise ConfigError(keys[2], f"{client_ca} is not a PEM CA certificate ({err})") from err
    return grpc.ssl_server_credentials([(key_pem, cert_pem)], root_certificates=ca_pem,
                                       require_client_auth=ca_pem is not None)


#: Server option of both servers: no SO_REUSEPORT. grpc sets it by default, and then a second server
#: started on a port the first one holds binds too, and the kernel splits new connections between the
#: two: a team's phones could land on different servers. Without it the second start fails (port in use).
NO_PORT_SHARING = ("grpc.so_reuseport", 0)


def _probe_bind(address: str, key: str) -> None:
    """Bind a throw-away socket the way grpc will (SO_REUSEADDR, no SO_REUSEPORT: ``NO_PORT_SHARING``;
    every resolved address, success if any binds), so that an unknown host or a port in use is reported
    with the system's reason, and grpc's C-core does not log its own multi-line error first."""
    host, _, port = address.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        infos = socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as err:
        raise ConfigError(key, f"cannot listen on {address!r}: host {host!r} does not resolve ({err.strerror or err})") from err
    reason = "no address"
    for family, type_, proto, _canon, sockaddr in infos:
        try:
            with socket.socket(family, type_, proto) as sock:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind(sockaddr)
            return
        except OSError as err:
            reason = err.strerror or str(err)
    raise ConfigError(key, f"cannot listen on {address!r}: {reason}")


def add_port(server, address: str, credentials: grpc.ServerCredentials | None = None, *, key: str = "address") -> int:
    """Bind ``server`` (grpc or grpc.aio) to ``address``; the bound port, or a ConfigError naming the address."""
    check_listen_address(address, key=key)
    if not address.startswith(_UNIX):
        _probe_bind(address, key)
    try:
        port = server.add_secure_port(address, credentials) if credentials is not None else server.add_insecure_port(address)
    except RuntimeError as err:  # grpcio >= 1.60; older versions return 0
        raise ConfigError(key, f"cannot listen on {address!r}: the host is not an address of this machine, "
                               "or the port is in use") from err
    if not port and not address.startswith(_UNIX):
        raise ConfigError(key, f"cannot listen on {address!r}: the host is not an address of this machine, or the port is in use")
    return port
