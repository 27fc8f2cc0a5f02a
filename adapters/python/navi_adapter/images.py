"""Frames on the wire: ``navi.v1.Image`` in RAW_RGB8 (3), PNG (2) or JPEG (1)."""

from __future__ import annotations

import enum
import io
import struct
import zlib

import numpy as np

from navi_adapter.proto import common_pb2


class Encoding(enum.Enum):
    RAW = "raw"
    PNG = "png"
    JPEG = "jpeg"


def encode_png(rgb: np.ndarray, level: int = 1) -> bytes:
    """A PNG (8-bit RGB, no filter) of an HxWx3 uint8 array, with zlib only."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, c = rgb.shape
    if c != 3:
        raise ValueError(f"expected HxWx3, got {rgb.shape}")
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, level)) + chunk(b"IEND", b"")


def encode_jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    try:
        from PIL import Image as PilImage
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RuntimeError("JPEG frames need Pillow (pip install pillow)") from e
    buf = io.BytesIO()
    PilImage.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(buf, "JPEG", quality=quality)
    return buf.getvalue()


def to_wire(rgb: np.ndarray, encoding: Encoding = Encoding.RAW) -> common_pb2.Image:
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"render() must return HxWx3 uint8, got shape {rgb.shape}")
    h, w, _ = rgb.shape
    if encoding is Encoding.RAW:
        return common_pb2.Image(
            encoding=common_pb2.IMAGE_ENCODING_RAW_RGB8, width=w, height=h, data=rgb.tobytes()
        )
    if encoding is Encoding.PNG:
        return common_pb2.Image(encoding=common_pb2.IMAGE_ENCODING_PNG, width=w, height=h, data=encode_png(rgb))
    return common_pb2.Image(encoding=common_pb2.IMAGE_ENCODING_JPEG, width=w, height=h, data=encode_jpeg(rgb))


def from_wire(img: common_pb2.Image) -> np.ndarray:
    """Decodes a RAW_RGB8 image (PNG/JPEG need Pillow)."""
    if img.encoding == common_pb2.IMAGE_ENCODING_RAW_RGB8:
        a = np.frombuffer(img.data, np.uint8)
        if a.size != img.width * img.height * 3:
            raise ValueError("RAW_RGB8 data does not match width * height * 3")
        return a.reshape(img.height, img.width, 3)
    from PIL import Image as PilImage

    return np.asarray(PilImage.open(io.BytesIO(img.data)).convert("RGB"))
