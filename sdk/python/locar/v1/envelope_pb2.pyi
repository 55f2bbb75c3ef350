from locar.v1 import types_pb2 as _types_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Envelope(_message.Message):
    __slots__ = ("team_id", "sender_id", "sequence", "sent_time_s", "vio", "range", "estimate", "announcement", "check_in", "check_in_round", "ground_truth", "estimate_batch", "notice", "recording_header")
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    SENDER_ID_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    SENT_TIME_S_FIELD_NUMBER: _ClassVar[int]
    VIO_FIELD_NUMBER: _ClassVar[int]
    RANGE_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    ANNOUNCEMENT_FIELD_NUMBER: _ClassVar[int]
    CHECK_IN_FIELD_NUMBER: _ClassVar[int]
    CHECK_IN_ROUND_FIELD_NUMBER: _ClassVar[int]
    GROUND_TRUTH_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_BATCH_FIELD_NUMBER: _ClassVar[int]
    NOTICE_FIELD_NUMBER: _ClassVar[int]
    RECORDING_HEADER_FIELD_NUMBER: _ClassVar[int]
    team_id: str
    sender_id: str
    sequence: int
    sent_time_s: float
    vio: _types_pb2.VioSample
    range: _types_pb2.RangeSample
    estimate: _types_pb2.PeerEstimate
    announcement: _types_pb2.NodeAnnouncement
    check_in: _types_pb2.CheckIn
    check_in_round: _types_pb2.CheckInRound
    ground_truth: _types_pb2.GroundTruthPose
    estimate_batch: _types_pb2.EstimateBatch
    notice: _types_pb2.SessionNotice
    recording_header: _types_pb2.RecordingHeader
    def __init__(self, team_id: _Optional[str] = ..., sender_id: _Optional[str] = ..., sequence: _Optional[int] = ..., sent_time_s: _Optional[float] = ..., vio: _Optional[_Union[_types_pb2.VioSample, _Mapping]] = ..., range: _Optional[_Union[_types_pb2.RangeSample, _Mapping]] = ..., estimate: _Optional[_Union[_types_pb2.PeerEstimate, _Mapping]] = ..., announcement: _Optional[_Union[_types_pb2.NodeAnnouncement, _Mapping]] = ..., check_in: _Optional[_Union[_types_pb2.CheckIn, _Mapping]] = ..., check_in_round: _Optional[_Union[_types_pb2.CheckInRound, _Mapping]] = ..., ground_truth: _Optional[_Union[_types_pb2.GroundTruthPose, _Mapping]] = ..., estimate_batch: _Optional[_Union[_types_pb2.EstimateBatch, _Mapping]] = ..., notice: _Optional[_Union[_types_pb2.SessionNotice, _Mapping]] = ..., recording_header: _Optional[_Union[_types_pb2.RecordingHeader, _Mapping]] = ...) -> None: ...
