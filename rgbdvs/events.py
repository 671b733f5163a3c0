"""DVS events: the record type, rasterisation (paper Eq. 1) and an emulator.

The emulator follows CARLA's ``sensor.camera.dvs``, itself a port of ESIM
(Rebecq et al., CoRL 2018): every pixel keeps a reference log-intensity level;
each time the pixel's log intensity crosses the reference by a contrast
threshold C an event is emitted, the reference moves by C, and the event's
timestamp is interpolated linearly between the two frames that bracket the
crossing.

Everything here is a pure numpy function; :class:`DVSEmulator` only keeps the
per-pixel state between frames and calls :func:`dvs_step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

__all__ = [
    "EVENT_DTYPE",
    "DVSEmulator",
    "crossing_counts",
    "crossing_times",
    "dvs_step",
    "emulate_events",
    "frame_intensity",
    "log_intensity",
    "luminance",
    "rasterize",
    "to_structured",
]

# CARLA's DVS event record (carla.DVSEvent); t in nanoseconds.
EVENT_DTYPE = np.dtype([("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("pol", np.bool_)])

# Luma weights CARLA's DVS uses (ITU-R BT.601).
LUMA_WEIGHTS = (0.2989, 0.587, 0.114)

# Smallest contrast threshold a noisy draw may produce (CARLA clamps at 0.01).
MIN_THRESHOLD = 0.01

_UINT16_MAX = np.iinfo(np.uint16).max
# "No event yet" for the refractory clock; NEVER + period cannot overflow.
_NEVER = np.iinfo(np.int64).min


# --------------------------------------------------------------------------- records


def _empty_events() -> np.ndarray:
    return np.zeros(0, dtype=EVENT_DTYPE)


def _check_finite(values: np.ndarray, name: str) -> None:
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        bad = values[~np.isfinite(values)][0]
        raise ValueError(f"events: column {name!r} contains a non-finite value ({bad})")


def _check_integer_valued(values: np.ndarray, name: str, *, what: str = "integers", kinds: str = "iub") -> None:
    if values.dtype.kind == "f":
        frac = values != np.round(values)
        if np.any(frac):
            raise ValueError(f"events: column {name!r} must hold {what}, got {values[frac][0]}")
    elif values.dtype.kind not in kinds:
        raise ValueError(f"events: column {name!r} has non-numeric dtype {values.dtype}")


def _coordinate(values: np.ndarray, name: str) -> np.ndarray:
    _check_finite(values, name)
    _check_integer_valued(values, name)
    if values.size and values.min() < 0:
        raise ValueError(f"events: negative coordinate {name}={values.min()}")
    if values.size and values.max() > _UINT16_MAX:
        raise ValueError(
            f"events: coordinate {name}={values.max()} does not fit uint16 (max {_UINT16_MAX})"
        )
    return values.astype(np.uint16)


def _timestamps(values: np.ndarray) -> np.ndarray:
    _check_finite(values, "t")
    # A float t like 0.5 would be truncated silently by int64: ask for ns instead.
    _check_integer_valued(values, "t", what="integer nanoseconds", kinds="iu")
    return values.astype(np.int64)


def _polarity(values: np.ndarray, name: str) -> np.ndarray:
    """Boolean polarity (True = ON) from bool, {0, 1} or {-1, +1} values."""
    if values.dtype.kind == "b":
        return values.astype(np.bool_)
    _check_finite(values, name)
    if values.dtype.kind not in "iuf":
        raise ValueError(f"events: column {name!r} has non-numeric dtype {values.dtype}")
    unknown = ~np.isin(values, (-1, 0, 1))
    if np.any(unknown):
        raise ValueError(
            f"events: unknown polarity {name}={values[unknown][0]} "
            "(expected {-1, +1}, {0, 1} or bool)"
        )
    # 0 means OFF only in the {0, 1} convention; with -1 present it is ambiguous.
    if np.any(values == -1) and np.any(values == 0):
        raise ValueError(
            f"events: polarity column {name!r} mixes the {{-1, +1}} and {{0, 1}} conventions"
        )
    return values > 0


def to_structured(events, columns: str = "txyp") -> np.ndarray:
    """Validate events and return them as a structured array of :data:`EVENT_DTYPE`.

    Parameters
    ----------
    events
        Either a structured array with fields ``x``, ``y``, ``t`` and one of ``pol``
        (CARLA) or ``p`` (tonic), or an ``(N, 4)`` numeric array whose columns are
        named by ``columns``. Polarity may be bool, {0, 1} or {-1, +1}.
    columns
        Column order of a plain ``(N, 4)`` array: a permutation of ``"txyp"``.
        The default is t, x, y, p; CARLA's ``DVSEventArray.to_array()`` gives
        ``"xytp"``.

    Timestamps are kept in the caller's units but must be integers (CARLA: ns).
    Coordinates must be non-negative integers; bounds against a sensor size are
    checked by :func:`rasterize`, which knows the size.
    """
    if sorted(columns) != sorted("txyp"):
        raise ValueError(f"columns must be a permutation of 'txyp', got {columns!r}")
    arr = np.asarray(events)

    if arr.dtype.names is not None:
        names = arr.dtype.names
        if arr.ndim != 1:
            raise ValueError(f"events: structured array must be 1-D, got shape {arr.shape}")
        missing = [f for f in ("x", "y", "t") if f not in names]
        if missing:
            raise ValueError(
                f"events: structured array lacks field(s) {missing}; has {list(names)}"
            )
        if "pol" in names and "p" in names:
            raise ValueError("events: structured array has both 'pol' and 'p'; keep one")
        if "pol" not in names and "p" not in names:
            raise ValueError(
                f"events: structured array lacks a polarity field ('pol' or 'p'); has {list(names)}"
            )
        pname = "pol" if "pol" in names else "p"
        cols = {"x": arr["x"], "y": arr["y"], "t": arr["t"], "p": arr[pname]}
    else:
        if arr.size == 0 and arr.ndim <= 2 and (arr.ndim < 2 or arr.shape[1] in (0, 4)):
            return _empty_events()
        if arr.ndim != 2:
            raise ValueError(
                f"events: expected an (N, 4) array, got ndim {arr.ndim} shape {arr.shape}"
            )
        if arr.shape[1] != 4:
            raise ValueError(
                f"events: expected 4 columns ({', '.join(columns)}), got {arr.shape[1]} "
                f"(shape {arr.shape})"
            )
        cols = {name: arr[:, i] for i, name in enumerate(columns)}
        pname = "p"

    out = np.empty(len(cols["t"]), dtype=EVENT_DTYPE)
    out["x"] = _coordinate(np.asarray(cols["x"]), "x")
    out["y"] = _coordinate(np.asarray(cols["y"]), "y")
    out["t"] = _timestamps(np.asarray(cols["t"]))
    out["pol"] = _polarity(np.asarray(cols["p"]), pname)
    return out


def rasterize(events, height: int = 128, width: int = 128, t0=None, t1=None) -> np.ndarray:
    """Binary event image, paper Eq. 1: ``(2, H, W)`` uint8, 255 where an event hit.

    Channel 0 is positive polarity, channel 1 negative. Only events with
    ``t0 <= t < t1`` count (either bound may be ``None``). Every event, inside
    the window or not, must lie on the ``height`` x ``width`` sensor.
    """
    for name, size in (("height", height), ("width", width)):
        if isinstance(size, bool) or not isinstance(size, Integral) or size <= 0:
            raise ValueError(f"rasterize: {name} must be a positive integer, got {size!r}")
    for name, bound in (("t0", t0), ("t1", t1)):
        # A NaN bound compares False with every t, so it would silently empty the window.
        if bound is not None and (isinstance(bound, bool) or not isinstance(bound, Real)
                                  or not math.isfinite(bound)):
            raise ValueError(f"rasterize: {name} must be a finite number of nanoseconds or None, got {bound!r}")
    if t0 is not None and t1 is not None and t1 < t0:
        raise ValueError(f"rasterize: reversed time window, t1={t1} < t0={t0}")
    ev = to_structured(events)
    out = np.zeros((2, height, width), dtype=np.uint8)
    if ev.size == 0:
        return out
    sensor = f"(H x W = {height} x {width})"
    if ev["x"].max() >= width:
        raise ValueError(
            f"rasterize: event x={ev['x'].max()} outside sensor of width {width} {sensor}"
        )
    if ev["y"].max() >= height:
        raise ValueError(
            f"rasterize: event y={ev['y'].max()} outside sensor of height {height} {sensor}"
        )

    keep = np.ones(ev.size, dtype=bool)
    if t0 is not None:
        keep &= ev["t"] >= t0
    if t1 is not None:
        keep &= ev["t"] < t1
    ev = ev[keep]
    pos = ev["pol"]
    # Fancy-index assignment: duplicates just write 255 twice.
    out[0, ev["y"][pos], ev["x"][pos]] = 255
    out[1, ev["y"][~pos], ev["x"][~pos]] = 255
    return out


# --------------------------------------------------------------------------- intensity


def luminance(rgb) -> np.ndarray:
    """I = 0.2989 R + 0.587 G + 0.114 B over the last axis (float64 for integer input)."""
    arr = np.asarray(rgb)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(
            f"luminance: last axis must hold 3 channels (R, G, B), got shape {arr.shape}"
        )
    if arr.dtype.kind not in "f":
        arr = arr.astype(np.float64)
    r, g, b = LUMA_WEIGHTS
    return r * arr[..., 0] + g * arr[..., 1] + b * arr[..., 2]


def frame_intensity(frame) -> np.ndarray:
    """Linear intensity ``(H, W)`` float64 of a frame, 1.0 meaning 8-bit white.

    * uint8 ``(H, W, 3)`` RGB or ``(H, W)`` grey: luminance / 255 (what CARLA sees).
    * float ``(H, W, 3)`` RGB or ``(H, W)``: linear light on the same scale, not
      clipped at 1 (so scene light can be emulated before the camera saturates).
    """
    arr = np.asarray(frame)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ValueError(f"frame: expected (H, W) or (H, W, 3), got shape {arr.shape}")
    if arr.dtype == np.uint8:
        scale = 1.0 / 255.0
    elif arr.dtype.kind == "f":
        scale = 1.0
    else:
        raise ValueError(f"frame: dtype must be uint8 or float, got {arr.dtype}")
    img = arr.astype(np.float64)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(img)):
            y, x = np.argwhere(~np.isfinite(img))[0][:2]
            raise ValueError(f"frame: non-finite value at (y={y}, x={x})")
        if img.size and img.min() < 0:
            y, x = np.argwhere(img < 0)[0][:2]
            raise ValueError(
                f"frame: negative intensity {img[y, x]} at (y={y}, x={x}); light is >= 0"
            )
    intensity = luminance(img) if img.ndim == 3 else img
    return intensity * scale


def log_intensity(intensity, use_log: bool = True, log_eps: float = 1e-3) -> np.ndarray:
    """The level the DVS compares: ``log(log_eps + I)``, or ``I`` when ``use_log`` is False."""
    intensity = np.asarray(intensity, dtype=np.float64)
    return np.log(log_eps + intensity) if use_log else intensity.copy()


# --------------------------------------------------------------------------- emulation


def _ns(t, name: str = "t_ns") -> int:
    if isinstance(t, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer number of nanoseconds, got {t!r}")
    if isinstance(t, Integral):
        return int(t)
    if isinstance(t, Real) and float(t).is_integer():
        return int(t)
    raise ValueError(f"{name} must be an integer number of nanoseconds, got {t!r}")


def crossing_counts(
    level_now: np.ndarray, reference: np.ndarray, c_pos: np.ndarray, c_neg: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Threshold crossings per pixel since the reference: ``(n_pos, n_neg)``, int64 each.

    ``n_pos = max{k >= 0 : reference + k c_pos <= level_now}`` and
    ``n_neg = max{k >= 0 : reference - k c_neg >= level_now}``; all arrays share one shape.

    The reference always lies within one threshold of the last level
    (reference - c_neg < level_prev < reference + c_pos), so every crossing
    counted here also lies beyond level_prev, as ESIM requires; and at most one
    of the two counts is non-zero.
    """
    n_pos = np.floor((level_now - reference) / c_pos)
    n_neg = np.floor((reference - level_now) / c_neg)
    n_pos = np.maximum(n_pos, 0).astype(np.int64)
    n_neg = np.maximum(n_neg, 0).astype(np.int64)
    # Division can round across a grid line: make "reference +/- k C" the rule.
    n_pos += reference + (n_pos + 1) * c_pos <= level_now
    n_pos -= (n_pos > 0) & (reference + n_pos * c_pos > level_now)
    n_neg += reference - (n_neg + 1) * c_neg >= level_now
    n_neg -= (n_neg > 0) & (reference - n_neg * c_neg < level_now)
    return n_pos, n_neg


def crossing_times(
    level: np.ndarray, level_prev: np.ndarray, level_now: np.ndarray, t_prev: int, t_now: int
) -> np.ndarray:
    """When the log intensity passed ``level``: int64 ns, linear between the frames.

    ``t = t_prev + trunc((level - level_prev) * dt / (level_now - level_prev))``,
    ``dt = t_now - t_prev``, clipped to ``[t_prev, t_now]`` (CARLA's formula and rounding).
    """
    dt = float(t_now - t_prev)
    offset = (level - level_prev) * dt / (level_now - level_prev)
    return t_prev + np.clip(offset, 0.0, dt).astype(np.int64)


@dataclass
class _ActivePixels:
    """The pixels with at least one crossing in a step, as flat (A,) arrays."""

    index: np.ndarray  # (A,) flat index into the (H, W) sensor
    reference: np.ndarray  # (A,) reference level before the step
    step: np.ndarray  # (A,) threshold in the direction of the change
    sign: np.ndarray  # (A,) +1.0 for ON, -1.0 for OFF
    count: np.ndarray  # (A,) int64 crossings
    level_prev: np.ndarray  # (A,)
    level_now: np.ndarray  # (A,)
    last_event_t: np.ndarray  # (A,) int64, updated as events are kept

    @classmethod
    def gather(cls, index: np.ndarray, **per_pixel: np.ndarray) -> "_ActivePixels":
        flat = {name: a.reshape(-1)[index] for name, a in per_pixel.items()}  # (H, W) -> (A,)
        return cls(index=index, **flat)


def _event_records(pixel: np.ndarray, t: np.ndarray, positive: np.ndarray, width: int) -> np.ndarray:
    """EVENT_DTYPE records of flat pixel indices ``pixel`` (N,) at times ``t`` (N,)."""
    ev = np.empty(pixel.size, dtype=EVENT_DTYPE)
    ev["y"], ev["x"] = pixel // width, pixel % width
    ev["t"] = t
    ev["pol"] = positive
    return ev


def _kept_crossings(
    px: _ActivePixels, t_prev: int, t_now: int, refractory_period_ns: int, width: int
) -> list[np.ndarray]:
    """Events of every crossing the refractory period keeps, one array per crossing index.

    The loop runs over the crossing index only: the refractory clock at a pixel
    depends on which of its earlier crossings were kept.
    """
    chunks = []
    for k in range(1, int(px.count.max()) + 1):
        sel = np.flatnonzero(px.count >= k)  # pixels with a k-th crossing
        level = px.reference[sel] + px.sign[sel] * k * px.step[sel]
        t_k = crossing_times(level, px.level_prev[sel], px.level_now[sel], t_prev, t_now)
        keep = px.last_event_t[sel] + refractory_period_ns <= t_k
        sel, t_k = sel[keep], t_k[keep]
        px.last_event_t[sel] = t_k
        chunks.append(_event_records(px.index[sel], t_k, px.sign[sel] > 0, width))
    return chunks


def dvs_step(
    level_prev: np.ndarray,
    level_now: np.ndarray,
    reference: np.ndarray,
    t_prev: int,
    t_now: int,
    c_pos: np.ndarray,
    c_neg: np.ndarray,
    last_event_t: np.ndarray,
    refractory_period_ns: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Events between two frames; pure function of the per-pixel state.

    ``level_*`` are ``(H, W)`` log intensities at ``t_prev`` < ``t_now``;
    ``reference`` the per-pixel reference levels; ``c_pos``/``c_neg`` the
    thresholds (scalars or ``(H, W)``); ``last_event_t`` each pixel's last kept
    event time (int64, ``iinfo(int64).min`` for none).

    Positive crossings are the levels ``reference + k * c_pos`` (k = 1, 2, ...)
    that are <= ``level_now``; negative ones ``reference - k * c_neg`` >=
    ``level_now`` (:func:`crossing_counts`). Each gives one event stamped by
    :func:`crossing_times`. The reference moves to the last crossing.

    Refractory period: an event less than ``refractory_period_ns`` after the
    pixel's last *kept* event is dropped, but the reference still moves past
    its level, as in CARLA/ESIM (so dropped brightness changes are lost, not
    deferred).

    Returns ``(events, new_reference, new_last_event_t)``; events are sorted
    by t, then y, then x.
    """
    if t_now <= t_prev:
        raise ValueError(f"dvs_step: t_now={t_now} must be after t_prev={t_prev}")
    level_prev = np.asarray(level_prev, dtype=np.float64)
    level_now = np.asarray(level_now, dtype=np.float64)  # (H, W)
    reference = np.asarray(reference, dtype=np.float64)
    shape = level_now.shape
    c_pos = np.broadcast_to(np.asarray(c_pos, dtype=np.float64), shape)
    c_neg = np.broadcast_to(np.asarray(c_neg, dtype=np.float64), shape)
    last_event_t = np.array(last_event_t, dtype=np.int64, copy=True)
    new_reference = reference.copy()

    n_pos, n_neg = crossing_counts(level_now, reference, c_pos, c_neg)  # (H, W) each
    count = n_pos + n_neg  # one of the two is zero
    active = np.flatnonzero(count)
    if active.size == 0:
        return _empty_events(), new_reference, last_event_t
    px = _ActivePixels.gather(
        active, reference=reference, step=np.where(n_pos > 0, c_pos, c_neg),
        sign=np.where(n_pos > 0, 1.0, -1.0), count=count, level_prev=level_prev,
        level_now=level_now, last_event_t=last_event_t,
    )
    chunks = _kept_crossings(px, t_prev, t_now, refractory_period_ns, shape[1])

    new_reference.reshape(-1)[active] = px.reference + px.sign * px.count * px.step
    last_event_t.reshape(-1)[active] = px.last_event_t
    events = np.concatenate(chunks)
    events = events[np.lexsort((events["x"], events["y"], events["t"]))]
    return events, new_reference, last_event_t


@dataclass
class DVSEmulator:
    """Frame-to-event emulator with CARLA ``sensor.camera.dvs`` defaults.

    Call :meth:`reset` with the first frame (or let the first :meth:`step` do
    it), then :meth:`step` with each later frame; reference levels, the last
    frame and the refractory clocks carry over between calls.

    Differences from CARLA, on purpose:

    * ``threshold_sigma``: per-pixel thresholds ~ N(C, sigma), clipped at
      :data:`MIN_THRESHOLD`, are drawn once per :meth:`reset` from
      ``np.random.default_rng(seed)`` (a fixed-pattern mismatch, reproducible
      with the seed); CARLA redraws them at every frame.
    * No "tolerance" skip of tiny changes: CARLA ignores |dL| <= 1e-6, which can
      lose a crossing for good when a small step straddles the reference grid.

    ``seed`` may be an int, ``None`` or a ``numpy.random.Generator``.
    """

    positive_threshold: float = 0.3
    negative_threshold: float = 0.3
    threshold_sigma: float = 0.0
    refractory_period_ns: int = 0
    use_log: bool = True
    log_eps: float = 1e-3
    seed: int | np.random.Generator | None = None

    _rng: np.random.Generator = field(init=False, repr=False)
    _reference: np.ndarray | None = field(default=None, init=False, repr=False)
    _level: np.ndarray | None = field(default=None, init=False, repr=False)
    _t: int | None = field(default=None, init=False, repr=False)
    _c_pos: np.ndarray | None = field(default=None, init=False, repr=False)
    _c_neg: np.ndarray | None = field(default=None, init=False, repr=False)
    _last_event_t: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("positive_threshold", "negative_threshold"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"DVSEmulator: {name} must be > 0, got {value}")
        if not np.isfinite(self.threshold_sigma) or self.threshold_sigma < 0:
            raise ValueError(
                f"DVSEmulator: threshold_sigma must be >= 0, got {self.threshold_sigma}"
            )
        self.refractory_period_ns = _ns(self.refractory_period_ns, "refractory_period_ns")
        if self.refractory_period_ns < 0:
            raise ValueError(
                f"DVSEmulator: refractory_period_ns must be >= 0, got {self.refractory_period_ns}"
            )
        if self.use_log and (not np.isfinite(self.log_eps) or self.log_eps <= 0):
            raise ValueError(f"DVSEmulator: log_eps must be > 0 with use_log, got {self.log_eps}")
        self._rng = np.random.default_rng(self.seed)

    @property
    def thresholds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel (positive, negative) thresholds drawn at the last reset."""
        if self._c_pos is None:
            raise ValueError("DVSEmulator: no thresholds before the first reset()")
        return self._c_pos.copy(), self._c_neg.copy()

    @property
    def reference(self) -> np.ndarray:
        """Per-pixel reference levels (copy)."""
        if self._reference is None:
            raise ValueError("DVSEmulator: no reference levels before the first reset()")
        return self._reference.copy()

    def _levels(self, frame) -> np.ndarray:
        return log_intensity(frame_intensity(frame), self.use_log, self.log_eps)

    def _draw(self, nominal: float, shape: tuple[int, ...]) -> np.ndarray:
        if self.threshold_sigma == 0:
            return np.full(shape, float(nominal))
        drawn = self._rng.normal(nominal, self.threshold_sigma, size=shape)
        return np.maximum(drawn, MIN_THRESHOLD)

    def reset(self, frame, t_ns) -> None:
        """Start a sequence: references := the frame's levels; refractory clocks cleared."""
        t = _ns(t_ns)
        level = self._levels(frame)
        if max(level.shape) > _UINT16_MAX + 1:
            raise ValueError(f"DVSEmulator: frame shape {level.shape} exceeds uint16 coordinates")
        self._level = level
        self._reference = level.copy()
        self._t = t
        self._c_pos = self._draw(self.positive_threshold, level.shape)
        self._c_neg = self._draw(self.negative_threshold, level.shape)
        self._last_event_t = np.full(level.shape, _NEVER, dtype=np.int64)

    def step(self, frame, t_ns) -> np.ndarray:
        """Events since the previous frame (EVENT_DTYPE, sorted by t, y, x)."""
        if self._level is None:
            self.reset(frame, t_ns)
            return _empty_events()
        t = _ns(t_ns)
        if t <= self._t:
            raise ValueError(f"DVSEmulator: t_ns={t} must increase (previous frame at {self._t})")
        level = self._levels(frame)
        if level.shape != self._level.shape:
            raise ValueError(
                f"DVSEmulator: frame size {level.shape} differs from {self._level.shape} "
                "given to reset(); call reset() for a new sensor size"
            )
        events, self._reference, self._last_event_t = dvs_step(
            self._level, level, self._reference, self._t, t,
            self._c_pos, self._c_neg, self._last_event_t, self.refractory_period_ns,
        )
        self._level, self._t = level, t
        return events


def emulate_events(frames, timestamps_ns, **emulator_kwargs) -> np.ndarray:
    """Events of a frame sequence: reset on the first frame, step through the rest."""
    timestamps = list(timestamps_ns)
    if len(frames) != len(timestamps):
        raise ValueError(f"emulate_events: {len(frames)} frames but {len(timestamps)} timestamps")
    if len(frames) == 0:
        return _empty_events()
    emulator = DVSEmulator(**emulator_kwargs)
    emulator.reset(frames[0], timestamps[0])
    chunks = [emulator.step(f, t) for f, t in zip(frames[1:], timestamps[1:])]
    return np.concatenate(chunks) if chunks else _empty_events()
