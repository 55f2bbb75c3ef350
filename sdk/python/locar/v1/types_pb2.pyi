from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TrackingState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TRACKING_STATE_UNSPECIFIED: _ClassVar[TrackingState]
    TRACKING_STATE_NORMAL: _ClassVar[TrackingState]
    TRACKING_STATE_LIMITED: _ClassVar[TrackingState]
    TRACKING_STATE_NOT_AVAILABLE: _ClassVar[TrackingState]
    TRACKING_STATE_RELOCALIZED: _ClassVar[TrackingState]

class NlosHint(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    NLOS_HINT_UNSPECIFIED: _ClassVar[NlosHint]
    NLOS_HINT_LOS: _ClassVar[NlosHint]
    NLOS_HINT_NLOS: _ClassVar[NlosHint]

class NodeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    NODE_KIND_UNSPECIFIED: _ClassVar[NodeKind]
    NODE_KIND_MOBILE: _ClassVar[NodeKind]
    NODE_KIND_STATIC: _ClassVar[NodeKind]
    NODE_KIND_BEACON: _ClassVar[NodeKind]

class RoundState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ROUND_STATE_UNSPECIFIED: _ClassVar[RoundState]
    ROUND_STATE_OPEN: _ClassVar[RoundState]
    ROUND_STATE_CLOSED: _ClassVar[RoundState]
    ROUND_STATE_CANCELLED: _ClassVar[RoundState]

class CheckInStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CHECK_IN_STATUS_UNSPECIFIED: _ClassVar[CheckInStatus]
    CHECK_IN_STATUS_PENDING: _ClassVar[CheckInStatus]
    CHECK_IN_STATUS_ACCEPTED: _ClassVar[CheckInStatus]
    CHECK_IN_STATUS_REJECTED: _ClassVar[CheckInStatus]

class NoticeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    NOTICE_KIND_UNSPECIFIED: _ClassVar[NoticeKind]
    NOTICE_KIND_INFO: _ClassVar[NoticeKind]
    NOTICE_KIND_DROPPED: _ClassVar[NoticeKind]
    NOTICE_KIND_PEER_JOINED: _ClassVar[NoticeKind]
    NOTICE_KIND_PEER_LEFT: _ClassVar[NoticeKind]
    NOTICE_KIND_BACK_PRESSURE: _ClassVar[NoticeKind]
TRACKING_STATE_UNSPECIFIED: TrackingState
TRACKING_STATE_NORMAL: TrackingState
TRACKING_STATE_LIMITED: TrackingState
TRACKING_STATE_NOT_AVAILABLE: TrackingState
TRACKING_STATE_RELOCALIZED: TrackingState
NLOS_HINT_UNSPECIFIED: NlosHint
NLOS_HINT_LOS: NlosHint
NLOS_HINT_NLOS: NlosHint
NODE_KIND_UNSPECIFIED: NodeKind
NODE_KIND_MOBILE: NodeKind
NODE_KIND_STATIC: NodeKind
NODE_KIND_BEACON: NodeKind
ROUND_STATE_UNSPECIFIED: RoundState
ROUND_STATE_OPEN: RoundState
ROUND_STATE_CLOSED: RoundState
ROUND_STATE_CANCELLED: RoundState
CHECK_IN_STATUS_UNSPECIFIED: CheckInStatus
CHECK_IN_STATUS_PENDING: CheckInStatus
CHECK_IN_STATUS_ACCEPTED: CheckInStatus
CHECK_IN_STATUS_REJECTED: CheckInStatus
NOTICE_KIND_UNSPECIFIED: NoticeKind
NOTICE_KIND_INFO: NoticeKind
NOTICE_KIND_DROPPED: NoticeKind
NOTICE_KIND_PEER_JOINED: NoticeKind
NOTICE_KIND_PEER_LEFT: NoticeKind
NOTICE_KIND_BACK_PRESSURE: NoticeKind

class Vec3(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ...) -> None: ...

class Vec2(_message.Message):
    __slots__ = ("x", "y")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ...) -> None: ...

class Quaternion(_message.Message):
    __slots__ = ("x", "y", "z", "w")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    W_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    w: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ..., w: _Optional[float] = ...) -> None: ...

class Pose(_message.Message):
    __slots__ = ("position_m", "orientation")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    orientation: Quaternion
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., orientation: _Optional[_Union[Quaternion, _Mapping]] = ...) -> None: ...

class VioSample(_message.Message):
    __slots__ = ("node_id", "time_s", "position_m", "orientation", "tracking_state")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    TRACKING_STATE_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    time_s: float
    position_m: Vec3
    orientation: Quaternion
    tracking_state: TrackingState
    def __init__(self, node_id: _Optional[str] = ..., time_s: _Optional[float] = ..., position_m: _Optional[_Union[Vec3, _Mapping]] = ..., orientation: _Optional[_Union[Quaternion, _Mapping]] = ..., tracking_state: _Optional[_Union[TrackingState, str]] = ...) -> None: ...

class RangeSample(_message.Message):
    __slots__ = ("initiator_id", "responder_id", "time_s", "distance_m", "rssi_dbm", "quality", "nlos_hint", "extras")
    class ExtrasEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    INITIATOR_ID_FIELD_NUMBER: _ClassVar[int]
    RESPONDER_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    RSSI_DBM_FIELD_NUMBER: _ClassVar[int]
    QUALITY_FIELD_NUMBER: _ClassVar[int]
    NLOS_HINT_FIELD_NUMBER: _ClassVar[int]
    EXTRAS_FIELD_NUMBER: _ClassVar[int]
    initiator_id: str
    responder_id: str
    time_s: float
    distance_m: float
    rssi_dbm: float
    quality: float
    nlos_hint: NlosHint
    extras: _containers.ScalarMap[str, float]
    def __init__(self, initiator_id: _Optional[str] = ..., responder_id: _Optional[str] = ..., time_s: _Optional[float] = ..., distance_m: _Optional[float] = ..., rssi_dbm: _Optional[float] = ..., quality: _Optional[float] = ..., nlos_hint: _Optional[_Union[NlosHint, str]] = ..., extras: _Optional[_Mapping[str, float]] = ...) -> None: ...

class PeerEstimate(_message.Message):
    __slots__ = ("display_id", "target_id", "time_s", "position_m", "yaw_offset_rad", "position_covariance_m2", "yaw_spread_rad", "converged", "position_in_camera_m", "target_vio_position_m", "sources")
    DISPLAY_ID_FIELD_NUMBER: _ClassVar[int]
    TARGET_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    YAW_OFFSET_RAD_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    YAW_SPREAD_RAD_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    POSITION_IN_CAMERA_M_FIELD_NUMBER: _ClassVar[int]
    TARGET_VIO_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    SOURCES_FIELD_NUMBER: _ClassVar[int]
    display_id: str
    target_id: str
    time_s: float
    position_m: Vec3
    yaw_offset_rad: float
    position_covariance_m2: _containers.RepeatedScalarFieldContainer[float]
    yaw_spread_rad: float
    converged: bool
    position_in_camera_m: Vec3
    target_vio_position_m: Vec3
    sources: int
    def __init__(self, display_id: _Optional[str] = ..., target_id: _Optional[str] = ..., time_s: _Optional[float] = ..., position_m: _Optional[_Union[Vec3, _Mapping]] = ..., yaw_offset_rad: _Optional[float] = ..., position_covariance_m2: _Optional[_Iterable[float]] = ..., yaw_spread_rad: _Optional[float] = ..., converged: _Optional[bool] = ..., position_in_camera_m: _Optional[_Union[Vec3, _Mapping]] = ..., target_vio_position_m: _Optional[_Union[Vec3, _Mapping]] = ..., sources: _Optional[int] = ...) -> None: ...

class NodeAnnouncement(_message.Message):
    __slots__ = ("node_id", "kind", "position_m", "scored", "uwb_address", "display_name", "time_s")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    SCORED_FIELD_NUMBER: _ClassVar[int]
    UWB_ADDRESS_FIELD_NUMBER: _ClassVar[int]
    DISPLAY_NAME_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    kind: NodeKind
    position_m: Vec3
    scored: bool
    uwb_address: int
    display_name: str
    time_s: float
    def __init__(self, node_id: _Optional[str] = ..., kind: _Optional[_Union[NodeKind, str]] = ..., position_m: _Optional[_Union[Vec3, _Mapping]] = ..., scored: _Optional[bool] = ..., uwb_address: _Optional[int] = ..., display_name: _Optional[str] = ..., time_s: _Optional[float] = ...) -> None: ...

class CameraIntrinsics(_message.Message):
    __slots__ = ("fx_px", "fy_px", "cx_px", "cy_px", "width_px", "height_px", "distortion")
    FX_PX_FIELD_NUMBER: _ClassVar[int]
    FY_PX_FIELD_NUMBER: _ClassVar[int]
    CX_PX_FIELD_NUMBER: _ClassVar[int]
    CY_PX_FIELD_NUMBER: _ClassVar[int]
    WIDTH_PX_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_PX_FIELD_NUMBER: _ClassVar[int]
    DISTORTION_FIELD_NUMBER: _ClassVar[int]
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    distortion: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, fx_px: _Optional[float] = ..., fy_px: _Optional[float] = ..., cx_px: _Optional[float] = ..., cy_px: _Optional[float] = ..., width_px: _Optional[int] = ..., height_px: _Optional[int] = ..., distortion: _Optional[_Iterable[float]] = ...) -> None: ...

class CheckIn(_message.Message):
    __slots__ = ("node_id", "time_s", "round_id", "tag_id", "tag_family", "tag_size_m", "corners_px", "camera_from_tag", "intrinsics", "vio_from_camera", "confidence", "image")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    ROUND_ID_FIELD_NUMBER: _ClassVar[int]
    TAG_ID_FIELD_NUMBER: _ClassVar[int]
    TAG_FAMILY_FIELD_NUMBER: _ClassVar[int]
    TAG_SIZE_M_FIELD_NUMBER: _ClassVar[int]
    CORNERS_PX_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FROM_TAG_FIELD_NUMBER: _ClassVar[int]
    INTRINSICS_FIELD_NUMBER: _ClassVar[int]
    VIO_FROM_CAMERA_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    time_s: float
    round_id: str
    tag_id: int
    tag_family: str
    tag_size_m: float
    corners_px: _containers.RepeatedCompositeFieldContainer[Vec2]
    camera_from_tag: Pose
    intrinsics: CameraIntrinsics
    vio_from_camera: Pose
    confidence: float
    image: bytes
    def __init__(self, node_id: _Optional[str] = ..., time_s: _Optional[float] = ..., round_id: _Optional[str] = ..., tag_id: _Optional[int] = ..., tag_family: _Optional[str] = ..., tag_size_m: _Optional[float] = ..., corners_px: _Optional[_Iterable[_Union[Vec2, _Mapping]]] = ..., camera_from_tag: _Optional[_Union[Pose, _Mapping]] = ..., intrinsics: _Optional[_Union[CameraIntrinsics, _Mapping]] = ..., vio_from_camera: _Optional[_Union[Pose, _Mapping]] = ..., confidence: _Optional[float] = ..., image: _Optional[bytes] = ...) -> None: ...

class GroundTruthPose(_message.Message):
    __slots__ = ("node_id", "time_s", "position_m", "orientation")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    time_s: float
    position_m: Vec3
    orientation: Quaternion
    def __init__(self, node_id: _Optional[str] = ..., time_s: _Optional[float] = ..., position_m: _Optional[_Union[Vec3, _Mapping]] = ..., orientation: _Optional[_Union[Quaternion, _Mapping]] = ...) -> None: ...

class NodeCheckInStatus(_message.Message):
    __slots__ = ("node_id", "status", "time_s", "detail", "assigned_tag_id")
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    ASSIGNED_TAG_ID_FIELD_NUMBER: _ClassVar[int]
    node_id: str
    status: CheckInStatus
    time_s: float
    detail: str
    assigned_tag_id: int
    def __init__(self, node_id: _Optional[str] = ..., status: _Optional[_Union[CheckInStatus, str]] = ..., time_s: _Optional[float] = ..., detail: _Optional[str] = ..., assigned_tag_id: _Optional[int] = ...) -> None: ...

class CheckInRound(_message.Message):
    __slots__ = ("round_id", "team_id", "state", "opened_time_s", "closes_time_s", "instruction", "node_statuses", "close_reason")
    ROUND_ID_FIELD_NUMBER: _ClassVar[int]
    TEAM_ID_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    OPENED_TIME_S_FIELD_NUMBER: _ClassVar[int]
    CLOSES_TIME_S_FIELD_NUMBER: _ClassVar[int]
    INSTRUCTION_FIELD_NUMBER: _ClassVar[int]
    NODE_STATUSES_FIELD_NUMBER: _ClassVar[int]
    CLOSE_REASON_FIELD_NUMBER: _ClassVar[int]
    round_id: str
    team_id: str
    state: RoundState
    opened_time_s: float
    closes_time_s: float
    instruction: str
    node_statuses: _containers.RepeatedCompositeFieldContainer[NodeCheckInStatus]
    close_reason: str
    def __init__(self, round_id: _Optional[str] = ..., team_id: _Optional[str] = ..., state: _Optional[_Union[RoundState, str]] = ..., opened_time_s: _Optional[float] = ..., closes_time_s: _Optional[float] = ..., instruction: _Optional[str] = ..., node_statuses: _Optional[_Iterable[_Union[NodeCheckInStatus, _Mapping]]] = ..., close_reason: _Optional[str] = ...) -> None: ...

class SessionNotice(_message.Message):
    __slots__ = ("kind", "message", "dropped_count", "node_id", "time_s")
    KIND_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    DROPPED_COUNT_FIELD_NUMBER: _ClassVar[int]
    NODE_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    kind: NoticeKind
    message: str
    dropped_count: int
    node_id: str
    time_s: float
    def __init__(self, kind: _Optional[_Union[NoticeKind, str]] = ..., message: _Optional[str] = ..., dropped_count: _Optional[int] = ..., node_id: _Optional[str] = ..., time_s: _Optional[float] = ...) -> None: ...

class EstimateBatch(_message.Message):
    __slots__ = ("display_id", "time_s", "estimates")
    DISPLAY_ID_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    display_id: str
    time_s: float
    estimates: _containers.RepeatedCompositeFieldContainer[PeerEstimate]
    def __init__(self, display_id: _Optional[str] = ..., time_s: _Optional[float] = ..., estimates: _Optional[_Iterable[_Union[PeerEstimate, _Mapping]]] = ...) -> None: ...

class RecordingHeader(_message.Message):
    __slots__ = ("name", "source_up_axis", "extra_meta_json", "range_extra_columns")
    NAME_FIELD_NUMBER: _ClassVar[int]
    SOURCE_UP_AXIS_FIELD_NUMBER: _ClassVar[int]
    EXTRA_META_JSON_FIELD_NUMBER: _ClassVar[int]
    RANGE_EXTRA_COLUMNS_FIELD_NUMBER: _ClassVar[int]
    name: str
    source_up_axis: str
    extra_meta_json: str
    range_extra_columns: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, name: _Optional[str] = ..., source_up_axis: _Optional[str] = ..., extra_meta_json: _Optional[str] = ..., range_extra_columns: _Optional[_Iterable[str]] = ...) -> None: ...
