"""DVS events the way CARLA's ``sensor.camera.dvs`` computes them, and the source switch.

CARLA's DVS camera renders its own frames with post-processing on, exactly as the RGB
camera does, and takes its intensity from those 8-bit colours: gray = 0.2989 R + 0.587 G +
0.114 B, then L = log(log_eps + gray / 255), and one event per crossing of ±C from each
pixel's reference level (SPEC.md, DVS). So its events see the tone-mapped, quantised image:
at night a one-code step of a dark pixel is a large log step (denser events than linear
light), and by day the tone curve compresses contrast (sparser events).

:func:`rgbdvs.events.DVSEmulator` already reads uint8 RGB frames this way (luminance / 255),
so the CARLA model is that emulator fed with the 8-bit frames; the ``"linear"`` source feeds
it the exposed linear light instead (the default source).

CARLA's threshold noise (``sigma_pos`` / ``sigma_neg``, here ``sigma_cp`` / ``sigma_cm``) and
refractory period (:class:`DVSNoise`) apply to either source: per-pixel thresholds
N(C, sigma), clipped at ``rgbdvs.events.MIN_THRESHOLD``, drawn per view from a seed, so one
seed gives the same events. With sigma 0 and no refractory period the emulator runs exactly
as the noiseless one, with no seed drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rgbdvs.synthetic.degradation import DVS_SOURCES
from rgbdvs.events import MIN_THRESHOLD, DVSEmulator, dvs_step, frame_intensity, log_intensity

__all__ = ["DVS_SOURCES", "DVSNoise", "carla_events", "child_seed", "linear_events", "events_for_source",
           "noisy_thresholds"]

_NEVER = np.iinfo(np.int64).min  # "no event yet" for the refractory clock (as rgbdvs.events)


def child_seed(seed, *key: int) -> np.random.SeedSequence:
    """An independent seed derived from ``seed`` (int, SeedSequence or None) and ``key``.

    Built from the spawn key rather than ``SeedSequence.spawn``, which counts its calls: the
    same (seed, key) gives the same child however often it is asked for.
    """
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + tuple(key), pool_size=ss.pool_size)


@dataclass(frozen=True)
class DVSNoise:
    """CARLA's DVS non-idealities: threshold noise sigma (ON, OFF) and refractory period."""

    sigma_cp: float = 0.0
    sigma_cm: float = 0.0
    refractory_ns: int = 0

    def __post_init__(self) -> None:
        for name in ("sigma_cp", "sigma_cm", "refractory_ns"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"DVSNoise.{name} must be finite and >= 0, got {value!r}")

    @property
    def is_ideal(self) -> bool:
        return self.sigma_cp == 0 and self.sigma_cm == 0 and self.refractory_ns == 0


def noisy_thresholds(shape: tuple[int, ...], c_pos: float, c_neg: float, noise: DVSNoise,
                     seed) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (ON, OFF) thresholds ~ N(C, sigma) clipped at MIN_THRESHOLD, from ``seed``."""
    rng = np.random.default_rng(seed)
    pos = np.maximum(c_pos + noise.sigma_cp * rng.standard_normal(shape), MIN_THRESHOLD)
    neg = np.maximum(c_neg + noise.sigma_cm * rng.standard_normal(shape), MIN_THRESHOLD)
    return pos, neg


def _check_frame_pair(frame0: np.ndarray, frame1: np.ndarray, *, uint8: bool, name: str) -> None:
    for k, f in enumerate((frame0, frame1)):
        if f.ndim != 3 or f.shape[2] != 3:
            raise ValueError(f"{name}: frame {k} must be (H, W, 3) RGB, got shape {f.shape}")
        if uint8 and f.dtype != np.uint8:
            raise ValueError(f"{name}: frame {k} must be 8-bit (uint8), got dtype {f.dtype}")
        if not uint8 and f.dtype.kind != "f":
            raise ValueError(f"{name}: frame {k} must hold float linear light, got dtype {f.dtype}")
    if frame0.shape != frame1.shape:
        raise ValueError(f"{name}: frame shapes differ: {frame0.shape} vs {frame1.shape}")


def _two_frame_events(frame0, frame1, t0_ns: int, t1_ns: int, emulator_kwargs: dict,
                      noise: DVSNoise | None = None, seed=None) -> np.ndarray:
    if noise is None or noise.is_ideal:
        emulator = DVSEmulator(**emulator_kwargs)
        emulator.reset(frame0, t0_ns)
        return emulator.step(frame1, t1_ns)
    return _noisy_two_frame_events(frame0, frame1, t0_ns, t1_ns, emulator_kwargs, noise, seed)


def _noisy_two_frame_events(frame0, frame1, t0_ns: int, t1_ns: int, emulator_kwargs: dict,
                            noise: DVSNoise, seed) -> np.ndarray:
    """The emulator's step from frame0 (the reference) to frame1 with per-pixel thresholds
    and a refractory period; the emulator's own checks run on its settings first."""
    settings = DVSEmulator(**emulator_kwargs)  # validates the kwargs, holds the defaults
    if settings.threshold_sigma != 0:
        raise ValueError("events with DVSNoise: give threshold noise as sigma_cp / sigma_cm, not threshold_sigma")
    level0, level1 = (log_intensity(frame_intensity(f), settings.use_log, settings.log_eps) for f in (frame0, frame1))
    c_pos, c_neg = noisy_thresholds(level0.shape, settings.positive_threshold, settings.negative_threshold,
                                    noise, seed)
    events, _, _ = dvs_step(level0, level1, level0, int(t0_ns), int(t1_ns), c_pos, c_neg,
                            np.full(level0.shape, _NEVER, np.int64), noise.refractory_ns)
    return events


def carla_events(frame0: np.ndarray, frame1: np.ndarray, t0_ns: int, t1_ns: int, *,
                 noise: DVSNoise | None = None, seed=None, **emulator_kwargs) -> np.ndarray:
    """CARLA-model events (``EVENT_DTYPE``) between two 8-bit tone-mapped RGB frames.

    ``frame0``/``frame1``: (H, W, 3) uint8 in RGB order, taken at ``t0_ns`` < ``t1_ns``.
    Thresholds etc. default to CARLA's (C = 0.3 both ways, sigma 0, no refractory period,
    log_eps 1e-3); ``emulator_kwargs`` go to :class:`rgbdvs.events.DVSEmulator`; ``noise``
    adds CARLA's threshold noise and refractory period, its thresholds drawn from ``seed``.
    """
    frame0, frame1 = np.asarray(frame0), np.asarray(frame1)
    _check_frame_pair(frame0, frame1, uint8=True, name="carla_events")
    return _two_frame_events(frame0, frame1, t0_ns, t1_ns, emulator_kwargs, noise, seed)


def linear_events(frame0: np.ndarray, frame1: np.ndarray, t0_ns: int, t1_ns: int, *,
                  noise: DVSNoise | None = None, seed=None, **emulator_kwargs) -> np.ndarray:
    """Events between two frames of exposed linear light ((H, W, 3) float, 1.0 = 8-bit white)."""
    frame0, frame1 = np.asarray(frame0), np.asarray(frame1)
    _check_frame_pair(frame0, frame1, uint8=False, name="linear_events")
    return _two_frame_events(frame0, frame1, t0_ns, t1_ns, emulator_kwargs, noise, seed)


_SOURCE_FUNCTIONS = {"carla": carla_events, "linear": linear_events}


def events_for_source(source: str, frames_8bit: np.ndarray | None, frames_linear: np.ndarray | None,
                      *, timestamps_ns: Sequence[int] = (0, 1), noise: DVSNoise | None = None,
                      seed=None, **emulator_kwargs) -> list[np.ndarray]:
    """Per-view events of one sample from the frames of the chosen DVS source.

    ``frames_8bit``: (2, V, H, W, 3) uint8 tone-mapped frames (needed for ``"carla"``);
    ``frames_linear``: (2, V, H, W, 3) float exposed linear light (needed for ``"linear"``);
    the other may be None. ``timestamps_ns``: the two frames' times. ``noise``: CARLA's
    threshold noise and refractory period; view v's thresholds come from ``child_seed(seed, v)``.
    Returns V arrays of ``rgbdvs.events.EVENT_DTYPE``, one per view in the frames' view order.
    """
    if source not in _SOURCE_FUNCTIONS:
        raise KeyError(f"unknown dvs_source {source!r}; valid: {', '.join(DVS_SOURCES)}")
    frames = frames_8bit if source == "carla" else frames_linear
    if frames is None:
        needed = "frames_8bit" if source == "carla" else "frames_linear"
        raise ValueError(f"events_for_source: dvs_source {source!r} needs {needed}, got None")
    frames = np.asarray(frames)
    if frames.ndim != 5 or frames.shape[0] != 2 or frames.shape[-1] != 3:
        raise ValueError(f"events_for_source: frames must be (2, V, H, W, 3), got shape {frames.shape}")
    t0, t1 = timestamps_ns
    fn = _SOURCE_FUNCTIONS[source]
    if noise is None or noise.is_ideal:  # the noiseless emulator, no seed needed
        return [fn(frames[0, v], frames[1, v], t0, t1, **emulator_kwargs) for v in range(frames.shape[1])]
    return [fn(frames[0, v], frames[1, v], t0, t1, noise=noise, seed=child_seed(seed, v), **emulator_kwargs)
            for v in range(frames.shape[1])]
