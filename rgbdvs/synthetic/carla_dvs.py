"""DVS events the way CARLA's ``sensor.camera.dvs`` computes them, and the source switch.

CARLA's DVS camera renders its own frames with post-processing on, exactly as the RGB
camera does, and takes its intensity from those 8-bit colours: gray = 0.2989 R + 0.587 G +
0.114 B, then L = log(log_eps + gray / 255), and one event per crossing of ±C from each
pixel's reference level (SPEC.md, DVS). So its events see the tone-mapped, quantised image:
at night a one-code step of a dark pixel is a large log step (denser events than linear
light), and by day the tone curve compresses contrast (sparser events).

:func:`rgbdvs.events.DVSEmulator` already reads uint8 RGB frames this way (luminance / 255),
so the CARLA model is that emulator fed with the 8-bit frames; the ``"linear"`` source feeds
it the exposed linear light instead (the generator's behaviour before this module).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rgbdvs.events import DVSEmulator

__all__ = ["DVS_SOURCES", "carla_events", "linear_events", "events_for_source"]

DVS_SOURCES = ("carla", "linear")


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


def _two_frame_events(frame0, frame1, t0_ns: int, t1_ns: int, emulator_kwargs: dict) -> np.ndarray:
    emulator = DVSEmulator(**emulator_kwargs)
    emulator.reset(frame0, t0_ns)
    return emulator.step(frame1, t1_ns)


def carla_events(frame0: np.ndarray, frame1: np.ndarray, t0_ns: int, t1_ns: int,
                 **emulator_kwargs) -> np.ndarray:
    """CARLA-model events (``EVENT_DTYPE``) between two 8-bit tone-mapped RGB frames.

    ``frame0``/``frame1``: (H, W, 3) uint8 in RGB order, taken at ``t0_ns`` < ``t1_ns``.
    Thresholds etc. default to CARLA's (C = 0.3 both ways, sigma 0, no refractory period,
    log_eps 1e-3); ``emulator_kwargs`` go to :class:`rgbdvs.events.DVSEmulator`.
    """
    frame0, frame1 = np.asarray(frame0), np.asarray(frame1)
    _check_frame_pair(frame0, frame1, uint8=True, name="carla_events")
    return _two_frame_events(frame0, frame1, t0_ns, t1_ns, emulator_kwargs)


def linear_events(frame0: np.ndarray, frame1: np.ndarray, t0_ns: int, t1_ns: int,
                  **emulator_kwargs) -> np.ndarray:
    """Events between two frames of exposed linear light ((H, W, 3) float, 1.0 = 8-bit white)."""
    frame0, frame1 = np.asarray(frame0), np.asarray(frame1)
    _check_frame_pair(frame0, frame1, uint8=False, name="linear_events")
    return _two_frame_events(frame0, frame1, t0_ns, t1_ns, emulator_kwargs)


_SOURCE_FUNCTIONS = {"carla": carla_events, "linear": linear_events}


def events_for_source(source: str, frames_8bit: np.ndarray | None, frames_linear: np.ndarray | None,
                      *, timestamps_ns: Sequence[int] = (0, 1), **emulator_kwargs) -> list[np.ndarray]:
    """Per-view events of one sample from the frames of the chosen DVS source.

    ``frames_8bit``: (2, V, H, W, 3) uint8 tone-mapped frames (needed for ``"carla"``);
    ``frames_linear``: (2, V, H, W, 3) float exposed linear light (needed for ``"linear"``);
    the other may be None. ``timestamps_ns``: the two frames' times. Returns V arrays of
    ``rgbdvs.events.EVENT_DTYPE``, one per view in the frames' view order.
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
    return [fn(frames[0, v], frames[1, v], t0, t1, **emulator_kwargs) for v in range(frames.shape[1])]
