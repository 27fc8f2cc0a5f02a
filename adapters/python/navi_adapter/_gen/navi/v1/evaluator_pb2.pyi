from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class EpisodeMetricsRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class EpisodeMetricsResponse(_message.Message):
    __slots__ = ("episode_id", "distance_to_goal_m", "success", "oracle_success", "spl", "path_length_m", "ndtw", "sdtw", "steps", "geodesic_start_to_goal_m", "success_radius_m", "stop_called", "collisions")
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    DISTANCE_TO_GOAL_M_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    ORACLE_SUCCESS_FIELD_NUMBER: _ClassVar[int]
    SPL_FIELD_NUMBER: _ClassVar[int]
    PATH_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    NDTW_FIELD_NUMBER: _ClassVar[int]
    SDTW_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    GEODESIC_START_TO_GOAL_M_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    STOP_CALLED_FIELD_NUMBER: _ClassVar[int]
    COLLISIONS_FIELD_NUMBER: _ClassVar[int]
    episode_id: str
    distance_to_goal_m: float
    success: bool
    oracle_success: bool
    spl: float
    path_length_m: float
    ndtw: float
    sdtw: float
    steps: int
    geodesic_start_to_goal_m: float
    success_radius_m: float
    stop_called: bool
    collisions: int
    def __init__(self, episode_id: _Optional[str] = ..., distance_to_goal_m: _Optional[float] = ..., success: _Optional[bool] = ..., oracle_success: _Optional[bool] = ..., spl: _Optional[float] = ..., path_length_m: _Optional[float] = ..., ndtw: _Optional[float] = ..., sdtw: _Optional[float] = ..., steps: _Optional[int] = ..., geodesic_start_to_goal_m: _Optional[float] = ..., success_radius_m: _Optional[float] = ..., stop_called: _Optional[bool] = ..., collisions: _Optional[int] = ...) -> None: ...

class TrajectoryRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class WorldPose(_message.Message):
    __slots__ = ("x_m", "y_m", "z_m", "yaw_deg")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    Z_M_FIELD_NUMBER: _ClassVar[int]
    YAW_DEG_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    z_m: float
    yaw_deg: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., z_m: _Optional[float] = ..., yaw_deg: _Optional[float] = ...) -> None: ...

class TrajectoryResponse(_message.Message):
    __slots__ = ("poses", "reference_path")
    POSES_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_PATH_FIELD_NUMBER: _ClassVar[int]
    poses: _containers.RepeatedCompositeFieldContainer[WorldPose]
    reference_path: _containers.RepeatedCompositeFieldContainer[WorldPose]
    def __init__(self, poses: _Optional[_Iterable[_Union[WorldPose, _Mapping]]] = ..., reference_path: _Optional[_Iterable[_Union[WorldPose, _Mapping]]] = ...) -> None: ...

class TopDownMapRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class TopDownMapResponse(_message.Message):
    __slots__ = ("png",)
    PNG_FIELD_NUMBER: _ClassVar[int]
    png: bytes
    def __init__(self, png: _Optional[bytes] = ...) -> None: ...
