"""The generator's degradation settings: how much the RGB camera loses, and the DVS model.

Pure data, no renderer (like ``rgbdvs.splits``): the data writer and reader take the field
names and types from here without importing the ray caster. Every default degrades nothing
(full night light, the camera's own read noise and gain cap, no lamp shadows, linear-light
DVS, no threshold noise), and only fields that differ from their default go into a sample's
metadata and a data cache key (:meth:`Degradation.non_default_fields`), so a set made with the
defaults has the same bytes, metadata and key whether a ``Degradation`` is given or not.

* ``night_light``: multiplies *all* light at night: moon and sky glow, street lamps,
  headlights, lit windows, vehicle lamps, glowing haze and rain streaks. The renderer is
  linear in its light sources, so this is applied as a factor on night frames' radiance.
  Day, morning and evening are unchanged. The default level is 1.
* ``read_noise`` (electrons) and ``gain_cap`` (the auto-exposure's largest gain) of the RGB
  camera (``rgbdvs.synthetic.camera.CameraModel``); at night the capped gain is what leaves
  the image dark, and read noise is what a dark pixel's few electrons drown in.
* ``lamp_occlusion``: a street lamp or headlight lights a point only if no scene box
  (building, pole, tree, vehicle, pedestrian) lies on the segment between them (shadows).
  Off by default: lamps light through everything.
* ``dvs_source``: "linear" (events from exposed linear light) or "carla" (CARLA's formula on
  the 8-bit frames), ``rgbdvs.synthetic.carla_dvs``.
* ``sigma_cp`` / ``sigma_cm``: CARLA's per-pixel threshold noise (``sigma_pos`` /
  ``sigma_neg``): each pixel's ON / OFF threshold ~ N(C, sigma), clipped at
  ``rgbdvs.events.MIN_THRESHOLD``, drawn from the sample's noise seed; CARLA's default 0.
* ``refractory_ns``: CARLA's refractory period. A sample has two frames, and all crossings of
  one pixel between them share one polarity, so it thins the raw event files but never
  changes the rasterised DVS image (the pixel fires at least once either way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Integral, Real

__all__ = ["DEFAULT_GAIN_CAP", "DEFAULT_READ_NOISE_E", "DVS_SOURCES", "Degradation", "META_TYPES",
           "parse_bool", "resolve_degradation"]

DVS_SOURCES = ("carla", "linear")
DEFAULT_READ_NOISE_E = 6.0  # CameraModel.read_noise_e
DEFAULT_GAIN_CAP = 3.0  # CameraModel.max_gain
MIN_GAIN = 0.3  # CameraModel.min_gain: a cap below it would invert the gain's clip range


def parse_bool(text) -> bool:
    """A metadata.csv cell ("True"/"False", as csv writes a bool) or a JSON bool."""
    if isinstance(text, bool):
        return text
    if str(text) not in ("True", "False"):
        raise ValueError(f"expected True or False, got {text!r}")
    return str(text) == "True"


# How each field is typed when read back from metadata.csv (rgbdvs.data.meta_record).
META_TYPES = {"night_light": float, "read_noise": float, "gain_cap": float, "lamp_occlusion": parse_bool,
              "dvs_source": str, "sigma_cp": float, "sigma_cm": float, "refractory_ns": int}


def _check_real(name: str, value, *, low: float, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) \
            or (value <= low if strict else value < low):
        bound = f"> {low}" if strict else f">= {low}"
        raise ValueError(f"Degradation.{name} must be a finite number {bound}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Degradation:
    """One setting of the generator's degradations; the defaults degrade nothing."""

    night_light: float = 1.0
    read_noise: float = DEFAULT_READ_NOISE_E
    gain_cap: float = DEFAULT_GAIN_CAP
    lamp_occlusion: bool = False
    dvs_source: str = "linear"
    sigma_cp: float = 0.0
    sigma_cm: float = 0.0
    refractory_ns: int = 0

    def __post_init__(self) -> None:
        checked = {"night_light": _check_real("night_light", self.night_light, low=0.0, strict=True),
                   "read_noise": _check_real("read_noise", self.read_noise, low=0.0, strict=False),
                   "gain_cap": _check_real("gain_cap", self.gain_cap, low=MIN_GAIN, strict=False),
                   "sigma_cp": _check_real("sigma_cp", self.sigma_cp, low=0.0, strict=False),
                   "sigma_cm": _check_real("sigma_cm", self.sigma_cm, low=0.0, strict=False)}
        if not isinstance(self.lamp_occlusion, bool):
            raise ValueError(f"Degradation.lamp_occlusion must be True or False, got {self.lamp_occlusion!r}")
        if self.dvs_source not in DVS_SOURCES:
            raise ValueError(f"Degradation.dvs_source must be one of {', '.join(DVS_SOURCES)}, "
                             f"got {self.dvs_source!r}")
        r = self.refractory_ns
        if isinstance(r, bool) or not isinstance(r, Integral) or r < 0:
            raise ValueError(f"Degradation.refractory_ns must be an integer number of nanoseconds >= 0, got {r!r}")
        checked["refractory_ns"] = int(r)
        for name, value in checked.items():  # ints given for floats compare and print as floats
            object.__setattr__(self, name, value)

    def non_default_fields(self) -> dict:
        """The fields that differ from their defaults, in field order: what a sample's
        metadata and a data cache key record (empty for the defaults)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) != f.default}

    @classmethod
    def from_meta(cls, meta: dict) -> "Degradation":
        """The settings a sample's metadata records (absent fields are defaults)."""
        return cls(**{f.name: META_TYPES[f.name](meta[f.name]) for f in fields(cls)
                      if meta.get(f.name) not in (None, "")})

    @property
    def changes_camera(self) -> bool:
        return self.read_noise != DEFAULT_READ_NOISE_E or self.gain_cap != DEFAULT_GAIN_CAP

    @property
    def noisy_dvs(self) -> bool:
        """Whether the DVS model departs from CARLA's defaults (threshold noise or refractory period)."""
        return self.sigma_cp > 0 or self.sigma_cm > 0 or self.refractory_ns > 0


def resolve_degradation(degradation: Degradation | None, dvs_source: str | None, *, where: str) -> Degradation:
    """The settings a call asks for: ``degradation`` (None: the defaults) with the separate
    ``dvs_source`` argument folded in; the two must agree where both are given."""
    if degradation is None:
        return Degradation() if dvs_source is None else Degradation(dvs_source=dvs_source)
    if not isinstance(degradation, Degradation):
        raise TypeError(f"{where}: degradation must be a Degradation or None, got {type(degradation).__name__}")
    if dvs_source is not None and dvs_source != degradation.dvs_source:
        raise ValueError(f"{where}: dvs_source {dvs_source!r} contradicts degradation.dvs_source "
                         f"{degradation.dvs_source!r}; give one of them")
    return degradation
