"""``locar serve``: the gRPC localization server for phones (docs/servers.md).

    locar serve [--config serve.toml] [--address 0.0.0.0:50051] [--token TEAM=TOKEN ...]
                [--broker mqtts://broker:8883 --broker-username U --broker-password P]
                [--tls-cert server.crt --tls-key server.key] [--rate 10] [--port-file FILE]

Flags override the config file. Stops gracefully on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import os

from locar.cli._types import positive_int, seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="TOML file with [server], [teams], [mqtt] and [filter] tables")
    parser.add_argument("--address", help="listen address host:port (port 0 = any free port); default 127.0.0.1:50051")
    parser.add_argument("--token", action="append", default=[], metavar="TEAM=TOKEN", help="team token (repeatable)")
    parser.add_argument("--allow-anonymous", action="store_true", default=None, help="accept calls without a token (development only)")
    parser.add_argument("--rate", dest="estimate_rate_hz", type=float, help="default estimate rate per phone, Hz (default 10)")
    parser.add_argument("--seed", type=seed, help="base seed (>= 0) of the per-phone filters (default 0)")
    parser.add_argument("--method", choices=["locar", "independent"], help="estimator (default locar)")
    parser.add_argument("--workers", dest="filter_workers", type=positive_int, help="filter threads, >= 1 (default 2)")
    parser.add_argument("--processes", dest="filter_processes", type=int,
                        help="run the filters in N worker processes to use N cores (default 0: in-process threads)")
    parser.add_argument("--strict", action="store_true", default=None,
                        help="end a session with INVALID_ARGUMENT on an invalid sample (default: drop, count, notify)")
    parser.add_argument("--broker", dest="broker_url", help="MQTT broker URL (mqtt://host:1883 or mqtts://host:8883)")
    parser.add_argument("--broker-username", help="MQTT user name (default: none)")
    parser.add_argument("--broker-password", help="MQTT password (or set LOCAR_BROKER_PASSWORD)")
    parser.add_argument("--broker-ca", dest="broker_ca_file", help="CA bundle for mqtts://")
    parser.add_argument("--instance-id", help="this instance's id on MQTT (default: random)")
    parser.add_argument("--tls-cert", help="server certificate (PEM); TLS with --tls-key")
    parser.add_argument("--tls-key", help="server private key (PEM)")
    parser.add_argument("--tls-client-ca", help="require client certificates signed by this CA (mTLS)")
    parser.add_argument("--port-file", help="write the bound port to this file once the server listens")


def team_tokens(pairs: list[str]) -> dict[str, tuple[str, ...]]:
    """Repeated ``--token TEAM=TOKEN`` options as {team: tokens} (both servers take them)."""
    from locar.errors import ConfigError

    tokens: dict[str, list[str]] = {}
    for pair in pairs:
        team, sep, token = pair.partition("=")
        if not sep or not team or not token:
            raise ConfigError("--token", f"expected TEAM=TOKEN, got {pair!r}")
        tokens.setdefault(team, []).append(token)
    return {team: tuple(values) for team, values in tokens.items()}


def _check_files(args: argparse.Namespace, config) -> None:
    """Fail before the server starts (the filter warm-up takes seconds) when a file it needs cannot be
    used: the MQTT CA bundle and the port file. The TLS files are checked where the server binds."""
    from locar.cli._files import check_input_file, check_output_file

    if config.broker_url and config.broker_ca_file:
        import ssl

        from locar.errors import ConfigError

        option = "--broker-ca" if args.broker_ca_file else f"mqtt.ca_file in {args.config}"
        check_input_file(config.broker_ca_file, option)
        try:
            ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT).load_verify_locations(cafile=config.broker_ca_file)
        except (ssl.SSLError, ValueError) as err:
            raise ConfigError(option, f"{config.broker_ca_file} is not a PEM CA bundle ({err})") from err
    if args.port_file:
        check_output_file(args.port_file, "--port-file")


def run(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    from locar.cli._files import writing
    from locar_server.config import ServerConfig, load_config
    from locar_server.localization import serve

    config = load_config(args.config) if args.config else ServerConfig()
    changes: dict = {}
    for key in ("address", "allow_anonymous", "estimate_rate_hz", "seed", "method", "filter_workers", "filter_processes", "broker_url",
                "broker_username", "broker_ca_file", "instance_id", "tls_cert", "tls_key", "tls_client_ca"):
        value = getattr(args, key)
        if value is not None:
            changes[key] = value
    password = args.broker_password or os.environ.get("LOCAR_BROKER_PASSWORD")
    if password:
        changes["broker_password"] = password
    if args.token:
        changes["tokens"] = {**dict(config.tokens), **team_tokens(args.token)}
    if args.strict:
        changes["invalid_sample_policy"] = "reject"
    config = config.replace(**changes)
    if not config.tokens and not config.allow_anonymous:
        from locar.errors import ConfigError

        raise ConfigError("teams", "no team tokens: give --token TEAM=TOKEN (or [teams] in --config), or --allow-anonymous for development")
    _check_files(args, config)

    def ready(port: int) -> None:
        host = config.address.rsplit(":", 1)[0]
        teams = len(config.tokens)
        print(f"locar serve: listening on {host}:{port} ({teams} team{'' if teams == 1 else 's'}, "
              f"{'TLS' if config.tls_cert else 'plaintext'}{', MQTT ' + config.broker_url if config.broker_url else ''})", flush=True)
        if args.port_file:
            with writing(args.port_file, "--port-file"):
                Path(args.port_file).write_text(f"{port}\n")

    asyncio.run(serve(config, ready=ready))  # returns after SIGINT/SIGTERM and a graceful shutdown
    print("locar serve: stopped", flush=True)
    return 0
