"""Scene description: yaw-rotated boxes on a ground plane, an ego car, weather and time.

Everything the renderer draws is a box (buildings, poles, lamp heads, vehicle bodies and
cabins, pedestrians, tree trunks and crowns) standing on the plane z = 0. Boxes move in a
straight line at their velocity; the ego car moves along its heading at `ego_speed`.
World frame: x east, y north, z up, metres; yaw counter-clockwise from +x, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from rgbdvs.constants import CLASSES
from rgbdvs.encoding import EXTRA_VEHICLE_COLOURS

# Class ids: 0..5 are the paper's 6 classes (CLASSES order); the rest are drawn in the
# palette image with CARLA's CityScapes colours but belong to none of the 6 mask channels.
EXTRA_CLASSES = ("building", "terrain", "vegetation", "sky", "truck", "bus")
CLASS_NAMES = CLASSES + EXTRA_CLASSES
CLASS_ID = {name: i for i, name in enumerate(CLASS_NAMES)}
EXTRA_PALETTE = {
    "building": (70, 70, 70),
    "terrain": (145, 170, 100),
    "vegetation": (107, 142, 35),
    "sky": (70, 130, 180),
    **EXTRA_VEHICLE_COLOURS,  # truck, bus: CARLA's own colours; the mask counts both as vehicle
}

# Surface textures a box can carry.
TEXTURE_PLAIN, TEXTURE_WINDOWS, TEXTURE_VEHICLE = 0, 1, 2

WEATHERS = ("sunny", "rainy", "foggy", "cloudy")
TIMES_OF_DAY = ("morning", "noon", "evening", "night")


@dataclass
class Box:
    """One yaw-rotated box; `center` is (x, y) of its footprint, it spans z0 .. z0 + size[2]."""

    center: tuple[float, float]
    size: tuple[float, float, float]  # length (along yaw), width, height in metres
    cls: str = "vehicle"
    yaw: float = 0.0
    z0: float = 0.0
    albedo: tuple[float, float, float] = (0.5, 0.5, 0.5)  # linear reflectance per channel
    velocity: tuple[float, float] = (0.0, 0.0)  # m/s in the world frame
    texture: int = TEXTURE_PLAIN
    emission: tuple[float, float, float] = (0.0, 0.0, 0.0)  # radiance added when lights are on


@dataclass
class BoxArray:
    """Struct-of-arrays form of many boxes, what the renderer casts against."""

    center: np.ndarray  # (N, 3) box centre, z included
    half: np.ndarray  # (N, 3) half extents along the box's own axes
    yaw: np.ndarray  # (N,)
    cls: np.ndarray  # (N,) int16 class id
    albedo: np.ndarray  # (N, 3) float32
    velocity: np.ndarray  # (N, 2)
    texture: np.ndarray  # (N,) int8
    emission: np.ndarray  # (N, 3) float32

    def __post_init__(self) -> None:
        n = len(self.yaw)
        for name, want in (("center", (n, 3)), ("half", (n, 3)), ("albedo", (n, 3)),
                           ("velocity", (n, 2)), ("emission", (n, 3)), ("cls", (n,)),
                           ("texture", (n,))):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"BoxArray.{name}: expected shape {want}, got {got}")

    def __len__(self) -> int:
        return len(self.yaw)

    @staticmethod
    def empty() -> "BoxArray":
        return BoxArray(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int16),
                        np.zeros((0, 3), np.float32), np.zeros((0, 2)), np.zeros(0, np.int8),
                        np.zeros((0, 3), np.float32))

    @staticmethod
    def from_boxes(boxes: Sequence[Box]) -> "BoxArray":
        if not boxes:
            return BoxArray.empty()
        for b in boxes:
            if b.cls not in CLASS_ID:
                raise ValueError(f"Box.cls {b.cls!r} is not one of {CLASS_NAMES}")
            if min(b.size) <= 0:
                raise ValueError(f"Box.size must be positive, got {b.size}")
        size = np.array([b.size for b in boxes], dtype=np.float64)
        center = np.array([(*b.center, b.z0 + s[2] / 2) for b, s in zip(boxes, size)])
        return BoxArray(
            center=center, half=size / 2, yaw=np.array([b.yaw for b in boxes], dtype=np.float64),
            cls=np.array([CLASS_ID[b.cls] for b in boxes], dtype=np.int16),
            albedo=np.array([b.albedo for b in boxes], dtype=np.float32),
            velocity=np.array([b.velocity for b in boxes], dtype=np.float64),
            texture=np.array([b.texture for b in boxes], dtype=np.int8),
            emission=np.array([b.emission for b in boxes], dtype=np.float32))

    def take(self, idx: np.ndarray) -> "BoxArray":
        return BoxArray(*(getattr(self, f)[idx] for f in BoxArray.__dataclass_fields__))

    @staticmethod
    def concat(parts: Sequence["BoxArray"]) -> "BoxArray":
        parts = [p for p in parts if len(p)] or [BoxArray.empty()]
        return BoxArray(*(np.concatenate([getattr(p, f) for p in parts])
                          for f in BoxArray.__dataclass_fields__))

    def at(self, t: float) -> "BoxArray":
        """The boxes moved to time t seconds (straight-line motion)."""
        moved = self.center.copy()
        moved[:, :2] += self.velocity * t
        return BoxArray(moved, self.half, self.yaw, self.cls, self.albedo, self.velocity,
                        self.texture, self.emission)


def rotate_z(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors by yaw (broadcast over the leading axes) about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], -1)


class Ground(Protocol):
    def shade(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) world x, y on the plane → (N,) int16 class id and (N, 3) float32 albedo."""


@dataclass
class UniformGround:
    """One class and one colour everywhere: for hand-built test scenes."""

    cls: str = "road"
    albedo: tuple[float, float, float] = (0.12, 0.12, 0.12)

    def shade(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.cls not in CLASS_ID:
            raise ValueError(f"UniformGround.cls {self.cls!r} is not one of {CLASS_NAMES}")
        n = np.shape(x)[0]
        return (np.full(n, CLASS_ID[self.cls], np.int16),
                np.broadcast_to(np.asarray(self.albedo, np.float32), (n, 3)).copy())


@dataclass
class Scene:
    """A street scene at time 0; frames are rendered at times t ≥ 0.

    `lamps` are street-lamp bulb positions (M, 3), lit at night; vehicles with
    TEXTURE_VEHICLE carry head- and tail-lights, lit at night, their headlights also light
    the road ahead of them. `ego_headlights` adds the ego car's own beams at night.
    """

    boxes: BoxArray | Sequence[Box] = field(default_factory=list)
    ground: Ground = field(default_factory=UniformGround)
    ego_xy: tuple[float, float] = (0.0, 0.0)
    ego_yaw: float = 0.0
    ego_speed: float = 0.0  # m/s along ego_yaw
    weather: str = "sunny"
    time_of_day: str = "noon"
    lamps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    ego_headlights: bool = True
    sun_azimuth: float | None = None  # radians; None → the time of day's default
    texture_seed: int = 0  # which windows are lit, rain streaks
    visibility_m: float | None = None  # fog's exp(−distance/visibility); None → the weather's default

    def __post_init__(self) -> None:
        if not isinstance(self.boxes, BoxArray):
            self.boxes = BoxArray.from_boxes(list(self.boxes))
        self.lamps = np.asarray(self.lamps, dtype=np.float64).reshape(-1, 3)
        if self.weather not in WEATHERS:
            raise ValueError(f"Scene.weather {self.weather!r} is not one of {WEATHERS}")
        if self.time_of_day not in TIMES_OF_DAY:
            raise ValueError(f"Scene.time_of_day {self.time_of_day!r} is not one of {TIMES_OF_DAY}")

    def ego_at(self, t: float) -> np.ndarray:
        """Ego (x, y) at time t."""
        c, s = np.cos(self.ego_yaw), np.sin(self.ego_yaw)
        return np.array(self.ego_xy, dtype=np.float64) + self.ego_speed * t * np.array([c, s])
