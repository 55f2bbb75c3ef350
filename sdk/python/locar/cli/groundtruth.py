"""``locar groundtruth``: the ground-truth (check-in logging) server and the export of its database.

    locar groundtruth serve --tag-map tags.toml --db field.sqlite [--address 0.0.0.0:50061]
                            [--token TEAM=TOKEN ...] [--broker mqtt://host:1883] [--round-interval 60]
    locar groundtruth export --db field.sqlite --out recordings/field-1 [--team TEAM]
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    serve = sub.add_parser("serve", help="run the ground-truth gRPC server (+ MQTT bridge)")
    serve.add_argument("--config", help="TOML file with [groundtruth], [teams] and [thresholds] sections")
    serve.add_argument("--tag-map", help="surveyed tag map (.toml or .json)")
    serve.add_argument("--db", help="SQLite database path (created if missing; WAL mode)")
    serve.add_argument("--address", help="listen address host:port (port 0 = any free port); default 127.0.0.1:50061")
    serve.add_argument("--token", action="append", default=[], metavar="TEAM=TOKEN", help="team token (repeatable)")
    serve.add_argument("--allow-anonymous", action="store_true", default=None, help="accept calls without a token (development only)")
    serve.add_argument("--broker", dest="broker_url", help="MQTT broker URL, e.g. mqtt://127.0.0.1:1883")
    serve.add_argument("--broker-username")
    serve.add_argument("--broker-password")
    serve.add_argument("--round-interval", dest="round_interval_s", type=float, help="open a round this often, seconds (0 = only by RPC)")
    serve.add_argument("--round-duration", dest="round_duration_s", type=float, help="deadline of a round, seconds (default 60)")
    serve.add_argument("--synchronous", choices=["FULL", "NORMAL"], help="SQLite synchronous mode (default FULL)")
    serve.add_argument("--tls-cert", help="PEM certificate: serve TLS (with --tls-key)")
    serve.add_argument("--tls-key", help="PEM private key of --tls-cert")
    serve.add_argument("--port-file", help="write the bound port to this file once the server listens")
    export = sub.add_parser("export", help="write a recording directory from a ground-truth database")
    export.add_argument("--db", required=True, help="SQLite database written by 'locar groundtruth serve'")
    export.add_argument("--out", required=True, help="output recording directory")
    export.add_argument("--team", help="team to export (required when the database holds several)")
    export.add_argument("--name", help="recording name (default groundtruth-TEAM)")


def _tokens(pairs: list[str]) -> dict[str, tuple[str, ...]]:
    from locar.errors import ConfigError

    tokens: dict[str, list[str]] = {}
    for pair in pairs:
        team, sep, token = pair.partition("=")
        if not sep or not team or not token:
            raise ConfigError("--token", f"expected TEAM=TOKEN, got {pair!r}")
        tokens.setdefault(team, []).append(token)
    return {team: tuple(values) for team, values in tokens.items()}


def run(args: argparse.Namespace) -> int:
    if args.action == "export":
        from locar_server.groundtruth_export import export_recording

        summary = export_recording(args.db, args.out, team=args.team, name=args.name)
        print(
            f"wrote {summary.path}: team {summary.team}, {summary.nodes} nodes, {summary.vio_rows} VIO rows, "
            f"{summary.range_rows} ranges, {summary.groundtruth_rows} ground-truth poses from {summary.check_ins} check-ins"
        )
        return 0
    return _serve(args)


def _serve(args: argparse.Namespace) -> int:
    import asyncio
    import os
    import signal

    from locar.errors import ConfigError
    from locar_server.groundtruth import GroundTruthServer, load_config

    config = load_config(
        args.config,
        tag_map=args.tag_map,
        db=args.db,
        address=args.address,
        allow_anonymous=args.allow_anonymous,
        broker_url=args.broker_url,
        broker_username=args.broker_username,
        broker_password=args.broker_password,
        round_interval_s=args.round_interval_s,
        round_duration_s=args.round_duration_s,
        synchronous=args.synchronous,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        tokens=_tokens(args.token),
    )
    if not config.tag_map:
        raise ConfigError("tag_map", "give --tag-map FILE (or tag_map in the [groundtruth] config section)")
    if not config.tokens and not config.allow_anonymous:
        raise ConfigError("teams", "no team tokens: give --token TEAM=TOKEN (or --allow-anonymous for development)")

    async def main() -> None:
        server = GroundTruthServer(config)
        port = await server.start()
        if args.port_file:
            tmp = f"{args.port_file}.tmp"
            with open(tmp, "w") as f:
                f.write(f"{port}\n")
            os.replace(tmp, args.port_file)
        print(f"locar groundtruth: listening on port {port}, database {config.db}", file=sys.stderr, flush=True)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await stop.wait()
        await server.stop(grace_s=2.0)

    asyncio.run(main())
    return 0
