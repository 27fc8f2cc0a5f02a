from navi_adapter._gen.navi.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ListEpisodesRequest(_message.Message):
    __slots__ = ("split", "page_size", "page_token")
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    PAGE_SIZE_FIELD_NUMBER: _ClassVar[int]
    PAGE_TOKEN_FIELD_NUMBER: _ClassVar[int]
    split: str
    page_size: int
    page_token: str
    def __init__(self, split: _Optional[str] = ..., page_size: _Optional[int] = ..., page_token: _Optional[str] = ...) -> None: ...

class EpisodeSummary(_message.Message):
    __slots__ = ("episode_id", "split", "scene_id")
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    SCENE_ID_FIELD_NUMBER: _ClassVar[int]
    episode_id: str
    split: str
    scene_id: str
    def __init__(self, episode_id: _Optional[str] = ..., split: _Optional[str] = ..., scene_id: _Optional[str] = ...) -> None: ...

class ListEpisodesResponse(_message.Message):
    __slots__ = ("episodes", "next_page_token")
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    NEXT_PAGE_TOKEN_FIELD_NUMBER: _ClassVar[int]
    episodes: _containers.RepeatedCompositeFieldContainer[EpisodeSummary]
    next_page_token: str
    def __init__(self, episodes: _Optional[_Iterable[_Union[EpisodeSummary, _Mapping]]] = ..., next_page_token: _Optional[str] = ...) -> None: ...

class BodySpec(_message.Message):
    __slots__ = ("hfov_deg", "image_width", "image_height", "forward_step_m", "turn_step_deg", "max_actions", "camera_height_m")
    HFOV_DEG_FIELD_NUMBER: _ClassVar[int]
    IMAGE_WIDTH_FIELD_NUMBER: _ClassVar[int]
    IMAGE_HEIGHT_FIELD_NUMBER: _ClassVar[int]
    FORWARD_STEP_M_FIELD_NUMBER: _ClassVar[int]
    TURN_STEP_DEG_FIELD_NUMBER: _ClassVar[int]
    MAX_ACTIONS_FIELD_NUMBER: _ClassVar[int]
    CAMERA_HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    hfov_deg: float
    image_width: int
    image_height: int
    forward_step_m: float
    turn_step_deg: float
    max_actions: int
    camera_height_m: float
    def __init__(self, hfov_deg: _Optional[float] = ..., image_width: _Optional[int] = ..., image_height: _Optional[int] = ..., forward_step_m: _Optional[float] = ..., turn_step_deg: _Optional[float] = ..., max_actions: _Optional[int] = ..., camera_height_m: _Optional[float] = ...) -> None: ...

class ResetRequest(_message.Message):
    __slots__ = ("split", "episode_id")
    SPLIT_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    split: str
    episode_id: str
    def __init__(self, split: _Optional[str] = ..., episode_id: _Optional[str] = ...) -> None: ...

class Observation(_message.Message):
    __slots__ = ("rgb", "actions_taken", "actions_remaining", "episode_over")
    RGB_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_TAKEN_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_REMAINING_FIELD_NUMBER: _ClassVar[int]
    EPISODE_OVER_FIELD_NUMBER: _ClassVar[int]
    rgb: _common_pb2.Image
    actions_taken: int
    actions_remaining: int
    episode_over: bool
    def __init__(self, rgb: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., actions_taken: _Optional[int] = ..., actions_remaining: _Optional[int] = ..., episode_over: _Optional[bool] = ...) -> None: ...

class ResetResponse(_message.Message):
    __slots__ = ("session_id", "instruction", "observation", "body")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    INSTRUCTION_FIELD_NUMBER: _ClassVar[int]
    OBSERVATION_FIELD_NUMBER: _ClassVar[int]
    BODY_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    instruction: str
    observation: Observation
    body: BodySpec
    def __init__(self, session_id: _Optional[str] = ..., instruction: _Optional[str] = ..., observation: _Optional[_Union[Observation, _Mapping]] = ..., body: _Optional[_Union[BodySpec, _Mapping]] = ...) -> None: ...

class StepRequest(_message.Message):
    __slots__ = ("session_id", "action")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ACTION_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    action: _common_pb2.Action
    def __init__(self, session_id: _Optional[str] = ..., action: _Optional[_Union[_common_pb2.Action, str]] = ...) -> None: ...

class StepResponse(_message.Message):
    __slots__ = ("observation",)
    OBSERVATION_FIELD_NUMBER: _ClassVar[int]
    observation: Observation
    def __init__(self, observation: _Optional[_Union[Observation, _Mapping]] = ...) -> None: ...

class CloseRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class CloseResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...
