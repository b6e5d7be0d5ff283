"""Labelled pixel rectangles to draw on the image (the grid world's areas of interest, Fig. 4 of
the paper, once `vsrl.control.Area.pixel_rect` has turned their cells into pixels)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import NamedTuple


class PixelRect(NamedTuple):
    """Axis-aligned image rectangle in pixels; u is the column, v the row (v grows downward)."""

    label: str
    u_min: float
    v_min: float
    u_max: float
    v_max: float

    @property
    def width(self) -> float:
        return self.u_max - self.u_min

    @property
    def height(self) -> float:
        return self.v_max - self.v_min


def normalize_areas(areas) -> list[PixelRect]:
    """Accept the shapes callers naturally have at hand and return a list of `PixelRect`.

    Accepted: None; a mapping label -> (u_min, v_min, u_max, v_max); or an iterable whose items
    are `PixelRect`, (label, u_min, v_min, u_max, v_max), (label, rect), (rect, label), or a bare rect
    (labelled "area 1", "area 2", ... in order).
    """
    if areas is None:
        return []
    if isinstance(areas, Mapping):
        return [_make(label, rect) for label, rect in areas.items()]
    out = []
    for i, item in enumerate(areas):
        out.append(_from_item(item, default_label=f"area {i + 1}"))
    return out


def _from_item(item, default_label: str) -> PixelRect:
    if isinstance(item, PixelRect):
        return item
    item = tuple(item)
    if len(item) == 5 and isinstance(item[0], str):
        return _make(item[0], item[1:])
    if len(item) == 2 and isinstance(item[0], str):
        return _make(item[0], item[1])
    if len(item) == 2 and isinstance(item[1], str):
        return _make(item[1], item[0])
    if len(item) == 4:
        return _make(default_label, item)
    raise ValueError(f"cannot read an area from {item!r}")


def _make(label: str, rect: Iterable[float]) -> PixelRect:
    rect = tuple(float(x) for x in rect)
    if len(rect) != 4:
        raise ValueError(f"area {label!r}: expected (u_min, v_min, u_max, v_max), got {rect!r}")
    u_min, v_min, u_max, v_max = rect
    if u_max < u_min or v_max < v_min:
        raise ValueError(f"area {label!r}: max below min in {rect!r}")
    return PixelRect(str(label), u_min, v_min, u_max, v_max)
