"""Foxglove's views of the camera messages in a recording: the preview JPEGs as
`foxglove.CompressedImage`, the tracked points as `foxglove.ImageAnnotations`.

Foxglove's Image panel shows a channel whose schema is named `foxglove.CompressedImage`
(JSON: `data` a base64 string, `format` "jpeg") and draws `foxglove.ImageAnnotations` on
it, here a circle per tracked point (the tool orange, the target green, any other point
blue) with its name beside it; a point that was not found is left out. Schemas follow
docs.foxglove.dev/docs/sdk/schemas (the JSON encoding), restated here so that a recording
needs no Foxglove package. `nodes.record` writes them beside its other channels.
"""

from __future__ import annotations

import base64
import math
from typing import Any

from .schema import Image, Points

__all__ = ["ANNOTATIONS_SCHEMA", "IMAGE_SCHEMA", "compressed_image", "image_annotations"]

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
    "required": ["sec", "nsec"],
}
_XY = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
    "required": ["x", "y"],
}
_COLOR = {
    "type": "object",
    "properties": {c: {"type": "number"} for c in "rgba"},
    "required": list("rgba"),
}

IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}
"""JSON Schema of `foxglove.CompressedImage`."""

ANNOTATIONS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.ImageAnnotations",
    "type": "object",
    "properties": {
        "circles": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "position": _XY,
                    "diameter": {"type": "number"},
                    "thickness": {"type": "number"},
                    "fill_color": _COLOR,
                    "outline_color": _COLOR,
                },
            },
        },
        "points": {"type": "array", "items": {"type": "object"}},
        "texts": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "position": _XY,
                    "text": {"type": "string"},
                    "font_size": {"type": "number"},
                    "text_color": _COLOR,
                    "background_color": _COLOR,
                },
            },
        },
    },
    "required": ["circles", "points", "texts"],
}
"""JSON Schema of `foxglove.ImageAnnotations` (circles and texts; no point lists)."""

_COLORS = {
    "tool": {"r": 1.0, "g": 0.45, "b": 0.05, "a": 1.0},
    "target": {"r": 0.1, "g": 0.8, "b": 0.2, "a": 1.0},
}
_OTHER = {"r": 0.2, "g": 0.5, "b": 1.0, "a": 1.0}
_CLEAR = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}
_SHADE = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.5}


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def compressed_image(image: Image) -> dict[str, Any]:
    """`image` as a `foxglove.CompressedImage` (frame: the camera's name)."""
    return {
        "timestamp": _time(image.capture_ns),
        "frame_id": image.camera,
        "data": base64.b64encode(image.jpeg).decode("ascii"),
        "format": "jpeg",
    }


def image_annotations(points: Points, diameter_px: float = 14.0) -> dict[str, Any]:
    """The points found in `points` as circles with their names, at its capture time."""
    stamp = _time(points.capture_ns)
    circles, texts = [], []
    for p in points.points:
        if not (p.valid and math.isfinite(p.u) and math.isfinite(p.v)):
            continue
        color = _COLORS.get(p.name, _OTHER)
        circles.append(
            {
                "timestamp": stamp,
                "position": {"x": p.u, "y": p.v},
                "diameter": diameter_px,
                "thickness": 2.0,
                "fill_color": _CLEAR,
                "outline_color": color,
            }
        )
        texts.append(
            {
                "timestamp": stamp,
                "position": {"x": p.u + diameter_px, "y": p.v},
                "text": p.name,
                "font_size": 12.0,
                "text_color": color,
                "background_color": _SHADE,
            }
        )
    return {"circles": circles, "points": [], "texts": texts}
