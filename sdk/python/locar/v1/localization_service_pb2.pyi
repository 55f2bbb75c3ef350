from locar.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SessionJoin(_message.Message):
    __slots__ = ("team_id", "node_id", "kind", "intrinsics", "estimate_rate_hz", "uwb_address", "client_version", "site")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    INTRINSICS_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    UWB_ADDRESS_FIELD_NUMBER: _ClassVar[int]
    CLIENT_VERSION_FIELD_NUMBER: _ClassVar[int]
    SITE_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    node_id: str
    kind: _types_pb2.NodeKind
    intrinsics: _types_pb2.CameraIntrinsics
    estimate_rate_hz: float
    uwb_address: int
    client_version: str
    site: Site
    def __init__(self, team_id: _Optional[str] = ..., node_id: _Optional[str] = ..., kind: _Optional[_Union[_types_pb2.NodeKind, str]] = ..., intrinsics: _Optional[_Union[_types_pb2.CameraIntrinsics, _Mapping]] = ..., estimate_rate_hz: _Optional[float] = ..., uwb_address: _Optional[int] = ..., client_version: _Optional[str] = ..., site: _Optional[_Union[Site, _Mapping]] = ...) -> None: ...

class Site(_message.Message):
    __slots__ = ("floors", "floor_height_m")
    FLOORS_FIELD_NUMBER: _ClassVar[int]
    FLOOR_HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    floors: int
    floor_height_m: float
    def __init__(self, floors: _Optional[int] = ..., floor_height_m: _Optional[float] = ...) -> None: ...

class SessionLeave(_message.Message):
    __slots__ = ("reason",)
    REASON_FIELD_NUMBER: _ClassVar[int]
    reason: str
    def __init__(self, reason: _Optional[str] = ...) -> None: ...

class SessionRequest(_message.Message):
    __slots__ = ("join", "vio", "range", "announcement", "leave")
    JOIN_FIELD_NUMBER: _ClassVar[int]
    VIO_FIELD_NUMBER: _ClassVar[int]
    RANGE_FIELD_NUMBER: _ClassVar[int]
    ANNOUNCEMENT_FIELD_NUMBER: _ClassVar[int]
    LEAVE_FIELD_NUMBER: _ClassVar[int]
    join: SessionJoin
    vio: _types_pb2.VioSample
    range: _types_pb2.RangeSample
    announcement: _types_pb2.NodeAnnouncement
    leave: SessionLeave
    def __init__(self, join: _Optional[_Union[SessionJoin, _Mapping]] = ..., vio: _Optional[_Union[_types_pb2.VioSample, _Mapping]] = ..., range: _Optional[_Union[_types_pb2.RangeSample, _Mapping]] = ..., announcement: _Optional[_Union[_types_pb2.NodeAnnouncement, _Mapping]] = ..., leave: _Optional[_Union[SessionLeave, _Mapping]] = ...) -> None: ...

class SessionJoined(_message.Message):
    __slots__ = ("session_id", "team_id", "node_id", "estimate_rate_hz", "reorder_window_s", "max_message_bytes", "peers", "server_time_s", "site")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    REORDER_WINDOW_S_FIELD_NUMBER: _ClassVar[int]
    MAX_MESSAGE_BYTES_FIELD_NUMBER: _ClassVar[int]
    PEERS_FIELD_NUMBER: _ClassVar[int]
    SERVER_TIME_S_FIELD_NUMBER: _ClassVar[int]
    SITE_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    team_id: str
    node_id: str
    estimate_rate_hz: float
    reorder_window_s: float
    max_message_bytes: int
    peers: _containers.RepeatedCompositeFieldContainer[_types_pb2.NodeAnnouncement]
    server_time_s: float
    site: Site
    def __init__(self, session_id: _Optional[str] = ..., team_id: _Optional[str] = ..., node_id: _Optional[str] = ..., estimate_rate_hz: _Optional[float] = ..., reorder_window_s: _Optional[float] = ..., max_message_bytes: _Optional[int] = ..., peers: _Optional[_Iterable[_Union[_types_pb2.NodeAnnouncement, _Mapping]]] = ..., server_time_s: _Optional[float] = ..., site: _Optional[_Union[Site, _Mapping]] = ...) -> None: ...

class SessionResponse(_message.Message):
    __slots__ = ("joined", "estimates", "notice")
    JOINED_FIELD_NUMBER: _ClassVar[int]
    ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    NOTICE_FIELD_NUMBER: _ClassVar[int]
    joined: SessionJoined
    estimates: _types_pb2.EstimateBatch
    notice: _types_pb2.SessionNotice
    def __init__(self, joined: _Optional[_Union[SessionJoined, _Mapping]] = ..., estimates: _Optional[_Union[_types_pb2.EstimateBatch, _Mapping]] = ..., notice: _Optional[_Union[_types_pb2.SessionNotice, _Mapping]] = ...) -> None: ...

class GetEstimatesRequest(_message.Message):
    __slots__ = ("team_id", "display_id", "target_ids")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    DISPLAY_ID_FIELD_NUMBER: _ClassVar[int]
    TARGET_IDS_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    display_id: str
    target_ids: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, team_id: _Optional[str] = ..., display_id: _Optional[str] = ..., target_ids: _Optional[_Iterable[str]] = ...) -> None: ...

class GetEstimatesResponse(_message.Message):
    __slots__ = ("batch",)
    BATCH_FIELD_NUMBER: _ClassVar[int]
    batch: _types_pb2.EstimateBatch
    def __init__(self, batch: _Optional[_Union[_types_pb2.EstimateBatch, _Mapping]] = ...) -> None: ...

class GetSessionStatsRequest(_message.Message):
    __slots__ = ("team_id",)
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    def __init__(self, team_id: _Optional[str] = ...) -> None: ...

class NodeSessionStats(_message.Message):
    __slots__ = ("node_id", "connected", "vio_received", "ranges_received", "dropped", "estimates_sent", "last_time_s")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    CONNECTED_FIELD_NUMBER: _ClassVar[int]
    VIO_RECEIVED_FIELD_NUMBER: _ClassVar[int]
    RANGES_RECEIVED_FIELD_NUMBER: _ClassVar[int]
    DROPPED_FIELD_NUMBER: _ClassVar[int]
    ESTIMATES_SENT_FIELD_NUMBER: _ClassVar[int]
    LAST_TIME_S_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    connected: bool
    vio_received: int
    ranges_received: int
    dropped: int
    estimates_sent: int
    last_time_s: float
    def __init__(self, node_id: _Optional[str] = ..., connected: _Optional[bool] = ..., vio_received: _Optional[int] = ..., ranges_received: _Optional[int] = ..., dropped: _Optional[int] = ..., estimates_sent: _Optional[int] = ..., last_time_s: _Optional[float] = ...) -> None: ...

class RemoteStats(_message.Message):
    __slots__ = ("events_received", "invalid_dropped", "off_clock_dropped", "overflow_dropped", "source_limit_dropped", "ranges_shed", "fused_estimates_ignored", "undecodable_dropped")
    EVENTS_RECEIVED_FIELD_NUMBER: _ClassVar[int]
    INVALID_DROPPED_FIELD_NUMBER: _ClassVar[int]
    OFF_CLOCK_DROPPED_FIELD_NUMBER: _ClassVar[int]
    OVERFLOW_DROPPED_FIELD_NUMBER: _ClassVar[int]
    SOURCE_LIMIT_DROPPED_FIELD_NUMBER: _ClassVar[int]
    RANGES_SHED_FIELD_NUMBER: _ClassVar[int]
    FUSED_ESTIMATES_IGNORED_FIELD_NUMBER: _ClassVar[int]
    UNDECODABLE_DROPPED_FIELD_NUMBER: _ClassVar[int]
    events_received: int
    invalid_dropped: int
    off_clock_dropped: int
    overflow_dropped: int
    source_limit_dropped: int
    ranges_shed: int
    fused_estimates_ignored: int
    undecodable_dropped: int
    def __init__(self, events_received: _Optional[int] = ..., invalid_dropped: _Optional[int] = ..., off_clock_dropped: _Optional[int] = ..., overflow_dropped: _Optional[int] = ..., source_limit_dropped: _Optional[int] = ..., ranges_shed: _Optional[int] = ..., fused_estimates_ignored: _Optional[int] = ..., undecodable_dropped: _Optional[int] = ...) -> None: ...

class GetSessionStatsResponse(_message.Message):
    __slots__ = ("team_id", "nodes", "filter_cpu_s", "session_duration_s", "remote")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    NODES_FIELD_NUMBER: _ClassVar[int]
    FILTER_CPU_S_FIELD_NUMBER: _ClassVar[int]
    SESSION_DURATION_S_FIELD_NUMBER: _ClassVar[int]
    REMOTE_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    nodes: _containers.RepeatedCompositeFieldContainer[NodeSessionStats]
    filter_cpu_s: float
    session_duration_s: float
    remote: RemoteStats
    def __init__(self, team_id: _Optional[str] = ..., nodes: _Optional[_Iterable[_Union[NodeSessionStats, _Mapping]]] = ..., filter_cpu_s: _Optional[float] = ..., session_duration_s: _Optional[float] = ..., remote: _Optional[_Union[RemoteStats, _Mapping]] = ...) -> None: ...
