from locar.v1 import envelope_pb2 as _envelope_pb2
from locar.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CheckInRequest(_message.Message):
    __slots__ = ("team_id", "check_in")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    CHECK_IN_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    check_in: _types_pb2.CheckIn
    def __init__(self, team_id: _Optional[str] = ..., check_in: _Optional[_Union[_types_pb2.CheckIn, _Mapping]] = ...) -> None: ...

class CheckInResponse(_message.Message):
    __slots__ = ("status", "detail", "ground_truth", "round_id", "reason", "reprojection_error_px", "ambiguous")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    GROUND_TRUTH_FIELD_NUMBER: _ClassVar[int]
    ROUND_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    REPROJECTION_ERROR_PX_FIELD_NUMBER: _ClassVar[int]
    AMBIGUOUS_FIELD_NUMBER: _ClassVar[int]
    status: _types_pb2.CheckInStatus
    detail: str
    ground_truth: _types_pb2.GroundTruthPose
    round_id: str
    reason: str
    reprojection_error_px: float
    ambiguous: bool
    def __init__(self, status: _Optional[_Union[_types_pb2.CheckInStatus, str]] = ..., detail: _Optional[str] = ..., ground_truth: _Optional[_Union[_types_pb2.GroundTruthPose, _Mapping]] = ..., round_id: _Optional[str] = ..., reason: _Optional[str] = ..., reprojection_error_px: _Optional[float] = ..., ambiguous: _Optional[bool] = ...) -> None: ...

class OpenRoundRequest(_message.Message):
    __slots__ = ("team_id", "instruction", "duration_s", "node_ids")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    INSTRUCTION_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    NODE_IDS_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    instruction: str
    duration_s: float
    node_ids: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, team_id: _Optional[str] = ..., instruction: _Optional[str] = ..., duration_s: _Optional[float] = ..., node_ids: _Optional[_Iterable[str]] = ...) -> None: ...

class OpenRoundResponse(_message.Message):
    __slots__ = ("round",)
    ROUND_FIELD_NUMBER: _ClassVar[int]
    round: _types_pb2.CheckInRound
    def __init__(self, round: _Optional[_Union[_types_pb2.CheckInRound, _Mapping]] = ...) -> None: ...

class CloseRoundRequest(_message.Message):
    __slots__ = ("team_id", "round_id", "cancel")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    ROUND_ID_FIELD_NUMBER: _ClassVar[int]
    CANCEL_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    round_id: str
    cancel: bool
    def __init__(self, team_id: _Optional[str] = ..., round_id: _Optional[str] = ..., cancel: _Optional[bool] = ...) -> None: ...

class CloseRoundResponse(_message.Message):
    __slots__ = ("round",)
    ROUND_FIELD_NUMBER: _ClassVar[int]
    round: _types_pb2.CheckInRound
    def __init__(self, round: _Optional[_Union[_types_pb2.CheckInRound, _Mapping]] = ...) -> None: ...

class GetRoundRequest(_message.Message):
    __slots__ = ("team_id", "round_id")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    ROUND_ID_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    round_id: str
    def __init__(self, team_id: _Optional[str] = ..., round_id: _Optional[str] = ...) -> None: ...

class GetRoundResponse(_message.Message):
    __slots__ = ("round",)
    ROUND_FIELD_NUMBER: _ClassVar[int]
    round: _types_pb2.CheckInRound
    def __init__(self, round: _Optional[_Union[_types_pb2.CheckInRound, _Mapping]] = ...) -> None: ...

class WatchRoundsRequest(_message.Message):
    __slots__ = ("team_id",)
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    def __init__(self, team_id: _Optional[str] = ...) -> None: ...

class WatchRoundsResponse(_message.Message):
    __slots__ = ("round",)
    ROUND_FIELD_NUMBER: _ClassVar[int]
    round: _types_pb2.CheckInRound
    def __init__(self, round: _Optional[_Union[_types_pb2.CheckInRound, _Mapping]] = ...) -> None: ...

class LogTelemetryRequest(_message.Message):
    __slots__ = ("team_id", "envelope")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    ENVELOPE_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    envelope: _envelope_pb2.Envelope
    def __init__(self, team_id: _Optional[str] = ..., envelope: _Optional[_Union[_envelope_pb2.Envelope, _Mapping]] = ...) -> None: ...

class LogTelemetryResponse(_message.Message):
    __slots__ = ("logged_count", "dropped_count")
    LOGGED_COUNT_FIELD_NUMBER: _ClassVar[int]
    DROPPED_COUNT_FIELD_NUMBER: _ClassVar[int]
    logged_count: int
    dropped_count: int
    def __init__(self, logged_count: _Optional[int] = ..., dropped_count: _Optional[int] = ...) -> None: ...
