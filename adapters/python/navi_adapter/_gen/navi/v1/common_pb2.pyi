from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ImageEncoding(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    IMAGE_ENCODING_UNSPECIFIED: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_JPEG: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_PNG: _ClassVar[ImageEncoding]
    IMAGE_ENCODING_RAW_RGB8: _ClassVar[ImageEncoding]

class Action(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ACTION_UNSPECIFIED: _ClassVar[Action]
    ACTION_STOP: _ClassVar[Action]
    ACTION_MOVE_FORWARD: _ClassVar[Action]
    ACTION_TURN_LEFT: _ClassVar[Action]
    ACTION_TURN_RIGHT: _ClassVar[Action]
IMAGE_ENCODING_UNSPECIFIED: ImageEncoding
IMAGE_ENCODING_JPEG: ImageEncoding
IMAGE_ENCODING_PNG: ImageEncoding
IMAGE_ENCODING_RAW_RGB8: ImageEncoding
ACTION_UNSPECIFIED: Action
ACTION_STOP: Action
ACTION_MOVE_FORWARD: Action
ACTION_TURN_LEFT: Action
ACTION_TURN_RIGHT: Action

class Image(_message.Message):
    __slots__ = ("encoding", "width", "height", "data")
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    encoding: ImageEncoding
    width: int
    height: int
    data: bytes
    def __init__(self, encoding: _Optional[_Union[ImageEncoding, str]] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., data: _Optional[bytes] = ...) -> None: ...

class View(_message.Message):
    __slots__ = ("image", "yaw_in_scan_deg")
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    YAW_IN_SCAN_DEG_FIELD_NUMBER: _ClassVar[int]
    image: Image
    yaw_in_scan_deg: float
    def __init__(self, image: _Optional[_Union[Image, _Mapping]] = ..., yaw_in_scan_deg: _Optional[float] = ...) -> None: ...

class Scan(_message.Message):
    __slots__ = ("views",)
    VIEWS_FIELD_NUMBER: _ClassVar[int]
    views: _containers.RepeatedCompositeFieldContainer[View]
    def __init__(self, views: _Optional[_Iterable[_Union[View, _Mapping]]] = ...) -> None: ...

class Point2(_message.Message):
    __slots__ = ("x_px", "y_px")
    X_PX_FIELD_NUMBER: _ClassVar[int]
    Y_PX_FIELD_NUMBER: _ClassVar[int]
    x_px: float
    y_px: float
    def __init__(self, x_px: _Optional[float] = ..., y_px: _Optional[float] = ...) -> None: ...

class Mask(_message.Message):
    __slots__ = ("width", "height", "bits")
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    BITS_FIELD_NUMBER: _ClassVar[int]
    width: int
    height: int
    bits: bytes
    def __init__(self, width: _Optional[int] = ..., height: _Optional[int] = ..., bits: _Optional[bytes] = ...) -> None: ...

class SemanticSignature(_message.Message):
    __slots__ = ("room_type", "room_confidence", "objects", "description")
    ROOM_TYPE_FIELD_NUMBER: _ClassVar[int]
    ROOM_CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    OBJECTS_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    room_type: str
    room_confidence: float
    objects: _containers.RepeatedScalarFieldContainer[str]
    description: str
    def __init__(self, room_type: _Optional[str] = ..., room_confidence: _Optional[float] = ..., objects: _Optional[_Iterable[str]] = ..., description: _Optional[str] = ...) -> None: ...
