"""Configuration of ``locar serve``: one frozen dataclass, loaded from TOML and overridden by flags.

A config file looks like::

    [server]
    address = "0.0.0.0:50051"
    estimate_rate_hz = 10.0
    tls_cert = "/etc/locar/server.crt"   # TLS when cert and key are both given
    tls_key = "/etc/locar/server.key"

    [teams]                              # team id -> token (or list of tokens, for rotation)
    rescue-1 = "s3cret-token"
    rescue-2 = ["old-token", "new-token"]

    [mqtt]
    url = "mqtts://broker.example:8883"
    username = "locar-server"
    password = "..."

    [filter]                             # locar.core.config.FilterConfig overrides
    display_particles = 24

Unknown keys are errors (ConfigError naming the key), so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from locar.errors import ConfigError

METHODS = ("locar", "independent")
INVALID_SAMPLE_POLICIES = ("drop", "reject")


@dataclass(frozen=True)
class ServerConfig:
    """Every tunable of the localization server. Times in seconds, sizes in bytes, rates in Hz.

    tokens: team id -> accepted bearer tokens. Empty and ``allow_anonymous`` False = nobody gets in.
    allow_anonymous: accept calls without a token (development only); the team is then whatever the
        client names.
    estimate_rate_hz / min_/max_estimate_rate_hz: default and clamp of the per-session estimate rate.
    reorder_window_s: how far back in time one session's own samples may go (older: INVALID_ARGUMENT).
    max_clock_skew_s: a sample further than this from the team clock is rejected (one clock per team).
    stall_timeout_s: a phone silent this long no longer holds back its team's event release.
    peer_vio_rate_hz: teammates' VIO is thinned to this rate before it enters a phone's filter (the
        phone's own VIO is never thinned); 0 = every sample.
    max_lag_s: load shedding: a range that waited longer than this in the server before its filters got
        to it is dropped (counted, BACK_PRESSURE notice); 0 = never shed (exact reproducibility even
        when the filters fall behind).
    outbox_batches: estimate batches buffered per session; when a client does not read, the oldest is
        dropped (and counted), so a slow reader never blocks the others.
    team_queue_items: bounded inbound queue per team; a full queue back-pressures the senders.
    max_pending_events: hard cap of events waiting for the team watermark.
    max_phones_per_team / max_teams / max_remote_sources: caps on what clients can make the server hold
        (joins beyond them: RESOURCE_EXHAUSTED; unknown MQTT nodes beyond the cap are ignored, counted).
    team_idle_s: a team without sessions for this long is dropped from memory (its stats too).
    filter_workers: threads running filter updates (the event loop only does I/O and bookkeeping).
    filter_processes: 0 = filters run in those threads (one core at most: the numba kernels hold the GIL);
        N > 0 = in N worker processes, each team's filters in one of them (several cores, same results).
    filter_process_timeout_s: a worker process that does not answer one update within this long is
        taken as hung: it is killed and restarted, and its teams' sessions end with UNAVAILABLE.
    seed: base seed; each phone's filter gets ``phone_seed(seed, team, node)``.
    method: "locar" (collaborative RBPF) or "independent".
    invalid_sample_policy: "drop" (docs/protocol.md: an invalid sample is dropped, counted and reported
        in a DROPPED notice naming the field; the stream goes on) or "reject" (the stream ends with
        INVALID_ARGUMENT naming the field).
    filter: FilterConfig overrides (validated by FilterConfig.from_dict).
    broker_url / broker_username / broker_password / broker_ca_file: MQTT bridge (optional).
    instance_id: this server's id on MQTT (its own messages come back and are skipped).
    mqtt_vio_rate_hz: rate at which local phones' VIO is republished on MQTT (field devices share 10 Hz).
    mqtt_publish_estimates: also publish each phone filter's own estimates on ``.../{display}/estimate``
        (what its teammates elsewhere fuse), at mqtt_estimate_rate_hz of data time (devices publish 1 Hz).
    remote_hold_s: while a team has remote (MQTT) sources, release events this much later so that
        remote samples (which arrive with broker latency) are still in time order.
    max_message_bytes: largest request message; larger ones fail with RESOURCE_EXHAUSTED.
    receive_window_bytes: HTTP/2 receive window per stream (BDP probing off), so a phone faster than the
        server feels back-pressure after about this many bytes in flight, not after megabytes.
    keepalive_time_s / keepalive_timeout_s: HTTP/2 keepalive pings to detect dead phones.
    max_connection_idle_s: idle connections are closed after this long.
    grace_s: graceful shutdown: in-flight calls get this long to finish.
    tls_cert / tls_key / tls_client_ca: PEM paths; TLS when cert and key are given (mTLS with client CA).
    """

    address: str = "127.0.0.1:50051"
    tokens: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    allow_anonymous: bool = False
    estimate_rate_hz: float = 10.0
    min_estimate_rate_hz: float = 0.5
    max_estimate_rate_hz: float = 60.0
    reorder_window_s: float = 0.25
    max_clock_skew_s: float = 30.0
    stall_timeout_s: float = 1.0
    peer_vio_rate_hz: float = 10.0
    max_lag_s: float = 2.0
    outbox_batches: int = 8
    team_queue_items: int = 256
    max_pending_events: int = 100_000
    max_catchup_ticks: int = 50
    max_phones_per_team: int = 64
    max_teams: int = 1000
    max_remote_sources: int = 256
    team_idle_s: float = 60.0
    filter_workers: int = 2
    filter_processes: int = 0
    filter_process_timeout_s: float = 30.0
    seed: int = 0
    method: str = "locar"
    invalid_sample_policy: str = "drop"
    filter: Mapping[str, Any] = field(default_factory=dict)
    broker_url: str | None = None
    broker_username: str | None = None
    broker_password: str | None = None
    broker_ca_file: str | None = None
    instance_id: str = ""
    mqtt_vio_rate_hz: float = 10.0
    mqtt_publish_estimates: bool = True
    mqtt_estimate_rate_hz: float = 1.0
    remote_hold_s: float = 0.15
    max_message_bytes: int = 64 * 1024
    receive_window_bytes: int = 8 * 1024
    keepalive_time_s: float = 20.0
    keepalive_timeout_s: float = 10.0
    max_connection_idle_s: float = 600.0
    grace_s: float = 5.0
    tls_cert: str | None = None
    tls_key: str | None = None
    tls_client_ca: str | None = None

    def __post_init__(self) -> None:
        positive = ("estimate_rate_hz", "min_estimate_rate_hz", "max_estimate_rate_hz", "stall_timeout_s",
                    "max_clock_skew_s", "mqtt_vio_rate_hz", "mqtt_estimate_rate_hz", "keepalive_time_s", "keepalive_timeout_s",
                    "max_connection_idle_s", "team_idle_s", "filter_process_timeout_s")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(name, f"must be a positive number, got {value!r}")
        for name in ("reorder_window_s", "remote_hold_s", "grace_s", "peer_vio_rate_hz", "max_lag_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(name, f"must be >= 0, got {value!r}")
        for name in ("outbox_batches", "team_queue_items", "max_pending_events", "filter_workers", "max_catchup_ticks",
                     "max_phones_per_team", "max_teams", "max_remote_sources"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(name, f"must be an integer >= 1, got {value!r}")
        if not 4096 <= self.receive_window_bytes <= 64 * 1024 * 1024:
            raise ConfigError("receive_window_bytes", f"must be in 4 KiB .. 64 MiB, got {self.receive_window_bytes!r}")
        if not 1024 <= self.max_message_bytes <= 64 * 1024 * 1024:
            raise ConfigError("max_message_bytes", f"must be in 1 KiB .. 64 MiB, got {self.max_message_bytes!r}")
        if not self.min_estimate_rate_hz <= self.estimate_rate_hz <= self.max_estimate_rate_hz:
            raise ConfigError("estimate_rate_hz", f"{self.estimate_rate_hz} is outside {self.min_estimate_rate_hz}..{self.max_estimate_rate_hz}")
        if self.method not in METHODS:
            raise ConfigError("method", f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}")
        if not isinstance(self.filter_processes, int) or not 0 <= self.filter_processes <= 64:
            raise ConfigError("filter_processes", f"must be an integer in 0..64, got {self.filter_processes!r}")
        if self.invalid_sample_policy not in INVALID_SAMPLE_POLICIES:
            raise ConfigError("invalid_sample_policy", f"expected one of {', '.join(INVALID_SAMPLE_POLICIES)}, got {self.invalid_sample_policy!r}")
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ConfigError("tls_cert", "TLS needs both tls_cert and tls_key")
        for team, tokens in self.tokens.items():
            if not team or not tokens or not all(isinstance(t, str) and t for t in tokens):
                raise ConfigError(f"teams.{team}", "needs a non-empty token string (or a list of them)")

    def replace(self, **changes: Any) -> "ServerConfig":
        return dataclasses.replace(self, **changes)

    def filter_config(self):
        """The FilterConfig of every phone's filter (imports the estimator lazily)."""
        from locar.core.config import FilterConfig

        return FilterConfig.from_dict(dict(self.filter)) if self.filter else FilterConfig()


_SERVER_KEYS = {f.name for f in fields(ServerConfig)} - {"tokens", "filter", "broker_url", "broker_username",
                                                       "broker_password", "broker_ca_file"}
_MQTT_KEYS = {"url": "broker_url", "username": "broker_username", "password": "broker_password",
              "ca_file": "broker_ca_file", "vio_rate_hz": "mqtt_vio_rate_hz",
              "publish_estimates": "mqtt_publish_estimates", "estimate_rate_hz": "mqtt_estimate_rate_hz",
              "instance_id": "instance_id",
              "remote_hold_s": "remote_hold_s"}


def parse_tokens(table: Mapping[str, Any], *, source: str | None = None) -> dict[str, tuple[str, ...]]:
    tokens: dict[str, tuple[str, ...]] = {}
    for team, value in table.items():
        values = (value,) if isinstance(value, str) else value
        if not isinstance(values, (list, tuple)) or not values or not all(isinstance(v, str) and v for v in values):
            raise ConfigError(f"teams.{team}", "must be a token string or a list of token strings", source=source)
        tokens[str(team)] = tuple(values)
    return tokens


def config_from_dict(data: Mapping[str, Any], *, source: str | None = None, base: ServerConfig | None = None) -> ServerConfig:
    """Build a ServerConfig from the TOML layout in the module docstring (tables server/teams/mqtt/filter)."""
    changes: dict[str, Any] = {}
    for table in data:
        if table not in ("server", "teams", "mqtt", "filter"):
            raise ConfigError(table, "unknown table; expected [server], [teams], [mqtt] or [filter]", source=source)
    for key, value in dict(data.get("server", {})).items():
        if key not in _SERVER_KEYS:
            raise ConfigError(f"server.{key}", "unknown key", source=source)
        changes[key] = value
    for key, value in dict(data.get("mqtt", {})).items():
        if key not in _MQTT_KEYS:
            raise ConfigError(f"mqtt.{key}", f"unknown key; expected one of {', '.join(sorted(_MQTT_KEYS))}", source=source)
        changes[_MQTT_KEYS[key]] = value
    if "teams" in data:
        changes["tokens"] = parse_tokens(data["teams"], source=source)
    if "filter" in data:
        changes["filter"] = dict(data["filter"])
    try:
        config = (base or ServerConfig()).replace(**changes)
    except ConfigError as err:
        raise ConfigError(err.key, err.reason, source=source) from err
    except TypeError as err:
        raise ConfigError("server", str(err), source=source) from err
    if config.filter:
        config.filter_config()  # validate now, not at the first join
    return config


def load_config(path: str | Path, *, base: ServerConfig | None = None) -> ServerConfig:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError("config", f"cannot read {path}: {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("config", f"invalid TOML: {err}", source=str(path)) from err
    return config_from_dict(data, source=str(path), base=base)
