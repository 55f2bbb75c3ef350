"""``locar groundtruth``: the ground-truth (check-in logging) server and the export of its database.

    locar groundtruth serve --tag-map tags.toml --db field.sqlite [--address 0.0.0.0:50061]
                            [--token TEAM=TOKEN ...] [--broker mqtt://host:1883] [--round-interval 60]
    locar groundtruth export --db field.sqlite --out recordings/field-1 [--team TEAM]
    locar groundtruth round open|close|status|watch --server HOST:PORT --team TEAM --token TOKEN ...
"""

from __future__ import annotations

import argparse
import sys

from locar.cli.serve import team_tokens


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    serve = sub.add_parser("serve", help="run the ground-truth gRPC server (+ MQTT bridge)")
    serve.add_argument("--config", help="TOML file with [groundtruth], [teams] and [thresholds] sections")
    serve.add_argument("--tag-map", help="surveyed tag map (.toml or .json)")
    serve.add_argument("--db", help="SQLite database path (created if missing; WAL mode); default groundtruth.sqlite")
    serve.add_argument("--address", help="listen address host:port (port 0 = any free port); default 127.0.0.1:50061")
    serve.add_argument("--token", action="append", default=[], metavar="TEAM=TOKEN", help="team token (repeatable)")
    serve.add_argument("--allow-anonymous", action="store_true", default=None, help="accept calls without a token (development only)")
    serve.add_argument("--broker", dest="broker_url", help="MQTT broker URL, e.g. mqtt://127.0.0.1:1883")
    serve.add_argument("--broker-username", help="MQTT user name (default: none)")
    serve.add_argument("--broker-password", help="MQTT password (default: none)")
    serve.add_argument("--round-interval", dest="round_interval_s", type=float, help="open a round this often, seconds (default 0: only by RPC)")
    serve.add_argument("--round-duration", dest="round_duration_s", type=float, help="deadline of a round, seconds (default 60)")
    serve.add_argument("--synchronous", choices=["FULL", "NORMAL"], help="SQLite synchronous mode (default FULL)")
    serve.add_argument("--tls-cert", help="PEM certificate: serve TLS (with --tls-key)")
    serve.add_argument("--tls-key", help="PEM private key of --tls-cert")
    serve.add_argument("--port-file", help="write the bound port to this file once the server listens")
    round_ = sub.add_parser("round", help="operator: open, close, show or watch check-in rounds on a running server")
    round_.add_argument("op", choices=["open", "close", "status", "watch"],
                        help="open a round, close one, show one, or print every round update")
    round_.add_argument("--server", required=True, help="HOST:PORT of 'locar groundtruth serve'")
    round_.add_argument("--team", required=True, help="team id of the rounds")
    round_.add_argument("--token", required=True, help="the team's bearer token")
    round_.add_argument("--tls-ca", help="PEM CA certificate: connect with TLS")
    round_.add_argument("--round-id", help="round to close / show (close, status)")
    round_.add_argument("--duration", type=float, default=0.0, help="open: deadline in seconds (default: the server's)")
    round_.add_argument("--instruction", default="", help="open: text shown to users (default: none)")
    round_.add_argument("--node", action="append", default=[], help="open: expected node (repeatable; default every active node)")
    round_.add_argument("--cancel", action="store_true", help="close: cancel (discard its check-ins) instead")
    round_.add_argument("--count", type=int, default=0, help="watch: stop after this many updates (default 0: until interrupted)")
    export = sub.add_parser("export", help="write a recording directory from a ground-truth database")
    export.add_argument("--db", required=True, help="SQLite database written by 'locar groundtruth serve'")
    export.add_argument("--out", required=True, help="output recording directory")
    export.add_argument("--team", help="team to export (required when the database holds several)")
    export.add_argument("--name", help="recording name (default groundtruth-TEAM)")


def describe_round(r) -> str:
    """One line per round state, e.g. ``alpha-17-ab12 open until 1797064138.2: u1 accepted, u2 pending (tag 3)``."""
    from locar.v1 import types_pb2

    state = types_pb2.RoundState.Name(r.state).removeprefix("ROUND_STATE_").lower()
    nodes = []
    for s in r.node_statuses:
        text = f"{s.node_id} {types_pb2.CheckInStatus.Name(s.status).removeprefix('CHECK_IN_STATUS_').lower()}"
        if s.HasField("assigned_tag_id"):
            text += f" (tag {s.assigned_tag_id})"
        if s.detail:
            text += f" [{s.detail}]"
        nodes.append(text)
    when = f"until {r.closes_time_s:.1f}" if state == "open" else f"({r.close_reason or state})"
    return f"{r.round_id} {state} {when}: {', '.join(nodes)}"


def _round_command(args: argparse.Namespace) -> int:
    import grpc

    from locar.errors import ConfigError, TransportError
    from locar.v1 import groundtruth_service_pb2 as pb, groundtruth_service_pb2_grpc as pb_grpc

    if args.tls_ca:
        from locar.cli._files import os_reason
        from locar.errors import FileAccessError

        try:
            with open(args.tls_ca, "rb") as f:
                ca = f.read()
        except OSError as err:
            raise FileAccessError(args.tls_ca, f"cannot read the CA certificate: {os_reason(err)}", option="--tls-ca") from err
        channel = grpc.secure_channel(args.server, grpc.ssl_channel_credentials(root_certificates=ca))
    else:
        channel = grpc.insecure_channel(args.server)
    stub = pb_grpc.GroundTruthServiceStub(channel)
    metadata = [("authorization", f"Bearer {args.token}")]
    try:
        if args.op == "open":
            reply = stub.OpenRound(pb.OpenRoundRequest(team_id=args.team, instruction=args.instruction,
                                                       duration_s=args.duration, node_ids=args.node),
                                   metadata=metadata, timeout=10)
            print(describe_round(reply.round))
        elif args.op in ("close", "status"):
            if not args.round_id:
                raise ConfigError("--round-id", f"required for 'round {args.op}'")
            if args.op == "close":
                reply = stub.CloseRound(pb.CloseRoundRequest(team_id=args.team, round_id=args.round_id, cancel=args.cancel),
                                        metadata=metadata, timeout=10)
            else:
                reply = stub.GetRound(pb.GetRoundRequest(team_id=args.team, round_id=args.round_id), metadata=metadata, timeout=10)
            print(describe_round(reply.round))
        else:
            seen = 0
            for update in stub.WatchRounds(pb.WatchRoundsRequest(team_id=args.team), metadata=metadata):
                print(describe_round(update.round), flush=True)
                seen += 1
                if args.count and seen >= args.count:
                    break
    except grpc.RpcError as err:
        raise TransportError(f"round {args.op} failed: {err.code().name}: {err.details()}") from err
    finally:
        channel.close()
    return 0


def run(args: argparse.Namespace) -> int:
    if args.action == "round":
        return _round_command(args)
    if args.action == "export":
        from locar.cli._files import check_output_dir
        from locar_server.groundtruth_export import export_recording

        check_output_dir(args.out, "--out")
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

    from locar.cli._files import check_output_file, writing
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
        tokens=team_tokens(args.token),
    )
    if not config.tag_map:
        raise ConfigError("tag_map", "give --tag-map FILE (or tag_map in the [groundtruth] config section)")
    if not config.tokens and not config.allow_anonymous:
        raise ConfigError("teams", "no team tokens: give --token TEAM=TOKEN (or --allow-anonymous for development)")
    if args.port_file:
        check_output_file(args.port_file, "--port-file")

    async def main() -> None:
        server = GroundTruthServer(config)
        port = await server.start()
        if args.port_file:
            tmp = f"{args.port_file}.tmp"
            try:
                with writing(args.port_file, "--port-file"):
                    with open(tmp, "w") as f:
                        f.write(f"{port}\n")
                    os.replace(tmp, args.port_file)
            except BaseException:
                await server.stop(grace_s=0.0)
                raise
        print(f"locar groundtruth: listening on port {port}, database {config.db}", file=sys.stderr, flush=True)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await stop.wait()
        await server.stop(grace_s=2.0)

    asyncio.run(main())
    print("locar groundtruth: stopped", file=sys.stderr, flush=True)
    return 0
