"""``locar dashboard``: the field dashboard for one team, fed from the team's MQTT topics."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mqtt", required=True, metavar="URL", help="broker, e.g. mqtt://user:token@host:1883")
    parser.add_argument("--team", required=True, help="team id to show")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8080, help="HTTP port (default 8080)")
    parser.add_argument("--floor-height", type=float, default=4.0, metavar="M", help="floor height for the per-floor views, m (default %(default)s)")


def run(args: argparse.Namespace) -> int:
    import asyncio

    from locar_server.dashboard.feed import subscribe_dashboard
    from locar_server.dashboard.state import DashboardState
    from locar_server.dashboard.web import DashboardServer

    state = DashboardState(args.team, floor_height_m=args.floor_height)
    transport = subscribe_dashboard(state, args.mqtt)

    async def serve() -> None:
        server = DashboardServer(state)
        port = await server.start(args.host, args.port)
        print(f"dashboard for team {args.team}: http://{args.host}:{port}/  (Ctrl-C to stop)", flush=True)
        try:
            await asyncio.Event().wait()
        finally:
            await server.stop()

    try:
        asyncio.run(serve())
    finally:
        transport.close()
    return 0
