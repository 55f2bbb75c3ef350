"""Synthetic phone streams for the server tests: walkers in one room, true ranges with seeded noise.

``team_streams(nodes, duration_s, seed)`` returns the time-sorted list of ``(node, SessionRequest)`` every
phone would send: 60 Hz VIO (each node in its own VIO frame: a random yaw and origin) and 10 Hz ranges
(each phone initiates to its neighbours round robin, like the firmware). Deterministic per seed.
"""

from __future__ import annotations

import math

import numpy as np

from locar.v1 import localization_service_pb2 as svc_pb2
from locar.v1 import types_pb2


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0))


def team_streams(nodes: list[str], duration_s: float, seed: int, *, vio_hz: float = 60.0, range_hz: float = 10.0,
                 t0: float = 100.0, sigma_m: float = 0.05):
    rng = np.random.default_rng(seed)
    n = len(nodes)
    centres = rng.uniform(-5, 5, size=(n, 2))
    radii = rng.uniform(1.0, 3.0, size=n)
    speeds = rng.uniform(0.3, 0.6, size=n) * rng.choice([-1, 1], size=n)
    phases = rng.uniform(0, 2 * math.pi, size=n)
    frame_yaw = rng.uniform(-math.pi, math.pi, size=n)
    frame_origin = rng.uniform(-3, 3, size=(n, 3))

    def world(i: int, t: float) -> np.ndarray:
        a = phases[i] + speeds[i] * (t - t0)
        return np.array([centres[i, 0] + radii[i] * math.cos(a), 1.3, centres[i, 1] + radii[i] * math.sin(a)])

    out: list[tuple[float, int, str, svc_pb2.SessionRequest]] = []
    steps = int(duration_s * vio_hz)
    for i, node in enumerate(nodes):
        c, s = math.cos(frame_yaw[i]), math.sin(frame_yaw[i])
        for k in range(steps):
            t = t0 + k / vio_hz
            w = world(i, t) - frame_origin[i]
            # World -> this node's VIO frame: rotate by -frame_yaw about y.
            p = (c * w[0] - s * w[2], w[1], s * w[0] + c * w[2])
            heading = phases[i] + speeds[i] * (t - t0) - frame_yaw[i]
            vio = types_pb2.VioSample(node_id=node, time_s=t, position_m=types_pb2.Vec3(x=p[0], y=p[1], z=p[2]),
                                      orientation=types_pb2.Quaternion(**dict(zip("xyzw", _yaw_quat(heading)))),
                                      tracking_state=types_pb2.TRACKING_STATE_NORMAL)
            out.append((t, 0, node, svc_pb2.SessionRequest(vio=vio)))
        others = [j for j in range(n) if j != i]
        for k in range(int(duration_s * range_hz)):
            t = t0 + (k + (i + 0.5) / n) / range_hz
            j = others[k % len(others)]
            d = float(np.linalg.norm(world(i, t) - world(j, t)) + rng.normal(0, sigma_m))
            rs = types_pb2.RangeSample(initiator_id=node, responder_id=nodes[j], time_s=t, distance_m=max(d, 0.0))
            out.append((t, 1, node, svc_pb2.SessionRequest(range=rs)))
    out.sort(key=lambda item: (item[0], item[1], item[2]))
    return [(node, req) for _, _, node, req in out]


class PhoneClient:
    """One phone's Session over a real gRPC channel: join, send requests, collect what comes back."""

    def __init__(self, target: str, team: str, node: str, token: str | None, *, rate_hz: float = 0.0,
                 credentials=None, read: bool = True) -> None:
        import grpc

        from locar.v1 import localization_service_pb2_grpc as svc_grpc

        self.team, self.node = team, node
        self.channel = grpc.aio.secure_channel(target, credentials) if credentials else grpc.aio.insecure_channel(target)
        metadata = [("authorization", f"Bearer {token}")] if token is not None else []
        self.stub = svc_grpc.LocalizationServiceStub(self.channel)
        self.call = self.stub.Session(metadata=metadata)
        self.rate_hz = rate_hz
        self.joined = None
        self.batches: list = []
        self.notices: list = []
        self.read = read
        self._reader = None

    async def join(self, **extra):
        join = svc_pb2.SessionJoin(team_id=self.team, node_id=self.node, estimate_rate_hz=self.rate_hz, **extra)
        await self.call.write(svc_pb2.SessionRequest(join=join))
        response = await self.call.read()
        self.joined = response.joined
        if self.read:
            self.start_reading()
        return response

    def start_reading(self):
        import asyncio

        self._reader = asyncio.get_running_loop().create_task(self._read_all())

    async def _read_all(self):
        import grpc

        while True:
            response = await self.call.read()
            if response is grpc.aio.EOF:
                return
            if response.HasField("estimates"):
                self.batches.append(response.estimates)
            elif response.HasField("notice"):
                self.notices.append(response.notice)

    async def send(self, request) -> None:
        await self.call.write(request)

    def latest_time(self) -> float:
        return self.batches[-1].time_s if self.batches else -math.inf

    async def close(self) -> None:
        import asyncio

        try:
            await self.call.done_writing()
        except Exception:  # noqa: BLE001 - the call may already be over
            pass
        if self._reader is not None:
            # asyncio.wait: the reader's own end (EOF, a failed or cancelled call) is no error here, but a
            # cancellation of close() itself (a test's timeout) must propagate, not be swallowed, or a
            # stalled stream would pass unnoticed.
            await asyncio.wait({self._reader})
            if not self._reader.cancelled():
                self._reader.exception()  # retrieved: a failed call is an outcome the test checks elsewhere
        await self.channel.close()

    async def status(self):
        """Wait for the call to end; returns its grpc.StatusCode."""
        return await self.call.code()
