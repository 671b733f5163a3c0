"""Samples of sets A and B: random street scenes in the two towns, rendered twice.

Sample i of (set, split) is drawn from its own `SeedSequence([seed, set, split, i])`, so
any sample can be generated alone. Frame 1 is at t = 0, frame 2 (the "current" frame the
RGB image, mask and depth come from) at t = DT_S; the DVS sees the change between them.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import time
from dataclasses import dataclass, field

import numpy as np

from rgbdvs.constants import VIEWS
from rgbdvs.synthetic.degradation import Degradation, resolve_degradation
from rgbdvs.encoding import PALETTE, depth_to_log_gray, image_to_tensor, palette_to_mask, uint8_to_unit
from rgbdvs.events import rasterize
from rgbdvs.splits import DEFAULT_SIZES, SETS, SPLITS, SetSpec, split_spec  # noqa: F401 (re-exported)
from rgbdvs.synthetic.camera import CameraModel, CameraRig
from rgbdvs.synthetic.carla_dvs import DVS_SOURCES, DVSNoise, child_seed, events_for_source
from rgbdvs.synthetic.lighting import make_lighting
from rgbdvs.synthetic.render import render_frame
from rgbdvs.synthetic.scene import (CLASS_ID, CLASS_NAMES, EXTRA_PALETTE, TEXTURE_VEHICLE,
                                    TIMES_OF_DAY, WEATHERS, BoxArray, Scene)
from rgbdvs.synthetic.towns import Town, get_town

DT_S = 0.05  # frame interval: 20 Hz
DVS_SEED_KEY = 2  # child_seed(noise seed, DVS_SEED_KEY, view): the DVS thresholds' draw
DT_NS = int(round(DT_S * 1e9))
STATIC_RADIUS_M = 120.0  # buildings further than this are left out before casting
SMALL_RADIUS_M = 70.0  # poles and trees further than this too


def _region_x(town: Town, region: str) -> tuple[float, float]:
    size = town.cfg.size_m
    return {"all": (0.0, size), "west": (0.0, size / 2), "east": (size / 2, size)}[region]


# ---- scene sampling ----------------------------------------------------------------------
def _paint(rng: np.random.Generator) -> np.ndarray:
    base = [(0.05, 0.05, 0.05), (0.7, 0.7, 0.7), (0.4, 0.4, 0.42), (0.5, 0.05, 0.04),
            (0.05, 0.12, 0.45), (0.3, 0.3, 0.1), (0.6, 0.5, 0.1), (0.1, 0.3, 0.15)]
    return np.array(base[rng.integers(len(base))]) * rng.uniform(0.8, 1.2)


def _vehicle_rows(rng, x, y, yaw, speed) -> list[tuple]:
    """Boxes (cx, cy, z0, L, W, H, yaw, cls, albedo, texture) of one vehicle, by kind."""
    kind = rng.choice(["car", "truck", "bus", "bike", "motorcycle"], p=[0.6, 0.12, 0.08, 0.1, 0.1])
    paint, glass = _paint(rng), (0.05, 0.06, 0.08)
    c, s = np.cos(yaw), np.sin(yaw)

    def at(dx):  # a point dx metres ahead of the vehicle centre
        return x + dx * c, y + dx * s

    if kind == "car":
        L, W = rng.uniform(3.9, 4.9), rng.uniform(1.75, 1.95)
        return [(x, y, 0.25, L, W, rng.uniform(0.75, 0.95), yaw, "vehicle", paint, TEXTURE_VEHICLE),
                (*at(-0.2), 1.1, L * 0.5, W - 0.12, rng.uniform(0.5, 0.65), yaw, "vehicle", glass, 0)]
    if kind == "truck":
        L = rng.uniform(6.5, 9.0)
        return [(*at(L / 2 - 1.1), 0.4, 2.2, 2.35, 2.2, yaw, "truck", paint, TEXTURE_VEHICLE),
                (*at(-1.1), 0.6, L - 2.3, 2.45, rng.uniform(2.6, 3.2), yaw, "truck",
                 np.array((0.6, 0.6, 0.6)) * rng.uniform(0.6, 1.2), 0)]
    if kind == "bus":
        return [(x, y, 0.3, rng.uniform(10, 12), 2.5, 2.9, yaw, "bus", paint, TEXTURE_VEHICLE)]
    L = 1.7 if kind == "bike" else 2.1
    rider = _paint(rng)
    return [(x, y, 0.2, L, 0.5 if kind == "bike" else 0.7, 0.75, yaw, "vehicle", paint, TEXTURE_VEHICLE),
            (*at(-0.2), 0.9, 0.5, 0.45, 0.75, yaw, "vehicle", rider, 0)]


def _pedestrian_rows(rng, x, y, yaw) -> list[tuple]:
    h = rng.uniform(1.5, 1.9)
    clothes = _paint(rng)
    skin = np.array((0.55, 0.4, 0.3)) * rng.uniform(0.4, 1.2)
    return [(x, y, 0.0, 0.3, 0.48, h - 0.24, yaw, "pedestrian", clothes, 0),
            (x, y, h - 0.24, 0.22, 0.2, 0.24, yaw, "pedestrian", skin, 0)]


def _rows_to_boxes(rows: list[tuple], velocities: list[tuple[float, float]]) -> BoxArray:
    if not rows:
        return BoxArray.empty()
    a = np.array([r[:7] for r in rows], dtype=np.float64)
    n = len(rows)
    return BoxArray(center=np.stack([a[:, 0], a[:, 1], a[:, 2] + a[:, 5] / 2], 1), half=a[:, 3:6] / 2,
                    yaw=a[:, 6], cls=np.array([CLASS_ID[r[7]] for r in rows], np.int16),
                    albedo=np.array([r[8] for r in rows], np.float32),
                    velocity=np.array(velocities, np.float64).reshape(n, 2),
                    texture=np.array([r[9] for r in rows], np.int8), emission=np.zeros((n, 3), np.float32))


def _road_pose(rng, town: Town, x_lo: float, x_hi: float, near: np.ndarray | None = None,
               radius: float = 45.0):
    """A point on a road centre line (within the region, or near `near`) and the road's axis yaw."""
    size = town.cfg.size_m
    for _ in range(50):
        if rng.random() < 0.5:  # north–south road
            cand = town.xs[(town.xs > x_lo + 5) & (town.xs < x_hi - 5)]
            if near is not None:
                cand = cand[np.abs(cand - near[0]) < radius]
            if len(cand) == 0:
                continue
            x = rng.choice(cand)
            lo, hi = (30.0, size - 30.0) if near is None else (near[1] - radius, near[1] + radius)
            return np.array([x, rng.uniform(lo, hi)]), np.pi / 2
        cand = town.ys if near is None else town.ys[np.abs(town.ys - near[1]) < radius]
        if len(cand) == 0:
            continue
        y = rng.choice(cand)
        lo, hi = (x_lo + 15, x_hi - 15) if near is None else (max(x_lo, near[0] - radius), min(x_hi, near[0] + radius))
        if hi > lo:
            return np.array([rng.uniform(lo, hi), y]), 0.0
    raise RuntimeError(f"_road_pose: no road found in x ∈ [{x_lo}, {x_hi}] of {town.cfg.name}")


def sample_seed(set_name: str, split: str, index: int, seed: int, *stream: int) -> np.random.SeedSequence:
    """The seed of sample ``index`` of (set, split): the scene draw, or with ``stream`` (1) its noise."""
    return np.random.SeedSequence([seed, SETS.index(set_name), SPLITS.index(split), index, *stream])


@dataclass(frozen=True)
class _Ego:
    """Where the ego car drives: on its lane beside a road centre line."""

    centre: np.ndarray  # (2,) the point on the road's centre line it was placed by
    axis_yaw: float  # the road's axis: 0 (east–west) or pi/2 (north–south)
    yaw: float  # its heading, along the axis or against it
    xy: np.ndarray  # (2,) its position on the right-hand lane
    speed: float  # m/s along yaw

    @property
    def forward(self) -> np.ndarray:  # (2,) unit heading
        return np.array([np.cos(self.yaw), np.sin(self.yaw)])


def _sample_ego(rng: np.random.Generator, town: Town, x_range: tuple[float, float]) -> _Ego:
    """Right-hand traffic, on its lane, either way along the road; a quarter stand still."""
    centre, axis_yaw = _road_pose(rng, town, *x_range)
    yaw = axis_yaw + (np.pi if rng.random() < 0.5 else 0.0)
    right = np.array([np.sin(yaw), -np.cos(yaw)])
    speed = 0.0 if rng.random() < 0.25 else float(rng.uniform(3.0, 13.0))
    return _Ego(centre=centre, axis_yaw=axis_yaw, yaw=yaw, xy=centre + right * town.half_road / 2,
                speed=speed)


@dataclass
class _RoadUsers:
    """Vehicles and pedestrians placed so far: their box rows, velocities and centres."""

    ego_xy: np.ndarray  # (2,)
    rows: list[tuple] = field(default_factory=list)  # see _vehicle_rows
    velocities: list[tuple[float, float]] = field(default_factory=list)  # one per row
    centres: list[np.ndarray] = field(default_factory=list)  # (2,) each, the ego's excluded

    def free(self, p: np.ndarray, gap: float) -> bool:
        """Centre distances > gap; the ego keeps >= 10 m clear of vehicles so a bus cannot overlap it."""
        return np.hypot(*(p - self.ego_xy)) > max(gap, 10.0 if gap > 5 else gap) and \
            all(np.hypot(*(p - q)) > gap for q in self.centres)

    def add(self, rows: list[tuple], p: np.ndarray, yaw: float, speed: float) -> None:
        self.rows += rows
        self.velocities += [(speed * np.cos(yaw), speed * np.sin(yaw))] * len(rows)
        self.centres.append(p)

    def boxes(self) -> BoxArray:
        return _rows_to_boxes(self.rows, self.velocities)


def _vehicle_pose(rng, town: Town, x_range: tuple[float, float], ego: _Ego, first: bool):
    """Centre (2,), heading and whether it is parked, for one vehicle near the ego."""
    if first and rng.random() < 0.6:  # a car in the oncoming lane beside the ego
        c, ay = ego.centre + ego.forward * rng.uniform(-6, 6), ego.axis_yaw
    else:
        c, ay = _road_pose(rng, town, *x_range, near=ego.xy)
    yaw = ay + (np.pi if rng.random() < 0.5 else 0.0)
    right = np.array([np.sin(yaw), -np.cos(yaw)])
    parked = rng.random() < 0.25  # at the curb rather than mid-lane
    return c + right * ((town.half_road - 1.2) if parked else town.half_road / 2), yaw, parked


def _add_vehicles(rng, town: Town, x_range: tuple[float, float], ego: _Ego, users: _RoadUsers) -> None:
    """5 to 14 vehicle draws; those too close to another road user are dropped."""
    for k in range(int(rng.integers(5, 15))):
        p, yaw, parked = _vehicle_pose(rng, town, x_range, ego, first=k == 0)
        if not users.free(p, 7.0):
            continue
        speed = 0.0 if parked or rng.random() < 0.2 else rng.uniform(2.0, 12.0)
        users.add(_vehicle_rows(rng, p[0], p[1], yaw, speed), p, yaw, speed)


def _pedestrian_pose(rng, town: Town, x_range: tuple[float, float], ego: _Ego):
    """Centre (2,), heading and mode ("walk", "stand" on the pavement, or "cross" the road)."""
    c, ay = _road_pose(rng, town, *x_range, near=ego.xy, radius=35.0)
    side = 1 if rng.random() < 0.5 else -1
    across = np.array([np.sin(ay), -np.cos(ay)]) * side
    mode = rng.choice(["walk", "stand", "cross"], p=[0.7, 0.15, 0.15])
    if mode == "cross":
        return c + across * rng.uniform(-town.half_road, town.half_road), ay + side * np.pi / 2 + np.pi, mode
    p = c + across * rng.uniform(town.half_road + 0.6, town.curb - 0.4)
    return p, ay + (np.pi if rng.random() < 0.5 else 0.0), mode


def _add_pedestrians(rng, town: Town, x_range: tuple[float, float], ego: _Ego, users: _RoadUsers) -> None:
    """4 to 13 pedestrian draws; those too close to another road user are dropped."""
    for _ in range(int(rng.integers(4, 14))):
        p, yaw, mode = _pedestrian_pose(rng, town, x_range, ego)
        if not users.free(p, 2.5):
            continue
        speed = 0.0 if mode == "stand" else rng.uniform(0.8, 1.8)
        users.add(_pedestrian_rows(rng, p[0], p[1], yaw), p, yaw, speed)


def _static_near(town: Town, xy: np.ndarray) -> BoxArray:
    """The town's buildings within STATIC_RADIUS_M of xy, its poles and trees within SMALL_RADIUS_M."""
    static = town.near(xy, STATIC_RADIUS_M)
    small = static.cls != CLASS_ID["building"]
    far = np.hypot(static.center[:, 0] - xy[0], static.center[:, 1] - xy[1]) > SMALL_RADIUS_M
    return static.take(np.flatnonzero(~(small & far)))


# Mean sun azimuth (radians) per time of day; each scene adds ±0.5 rad.
_SUN_AZIMUTH = {"morning": 0.0, "noon": -np.pi / 2, "evening": np.pi, "night": 0.0}


def _scene_meta(spec: SetSpec, index: int, seed: int, scene: Scene) -> dict:
    meta = {"index": int(index), "set": spec.set_name, "split": spec.split, "town": spec.town,
            "region": spec.region, "weather": scene.weather, "time_of_day": scene.time_of_day,
            "ego_speed": round(scene.ego_speed, 4), "seed": int(seed)}
    if scene.visibility_m is not None:
        meta["visibility_m"] = scene.visibility_m
    return meta


def sample_scene(set_name: str, split: str, index: int, *, seed: int = 0,
                 stream: tuple[int, ...] = ()) -> tuple[Scene, dict]:
    """The random scene of sample `index` of (set, split) and its metadata.

    Every draw comes from one generator in a fixed order (conditions, ego, vehicles,
    pedestrians, sun, texture seed): reordering the helpers changes every sample.
    ``stream``: words appended to the sample's seed, another stream of scenes of the same
    split (the sweep set's, rgbdvs.synthetic.sweep); () is the data set's own.
    """
    spec = split_spec(set_name, split)
    if index < 0:
        raise ValueError(f"sample_scene: index must be ≥ 0, got {index}")
    rng = np.random.default_rng(sample_seed(set_name, split, index, seed, *stream))
    town = get_town(spec.town)
    x_range = _region_x(town, spec.region)
    weather = WEATHERS[rng.integers(len(WEATHERS))]
    time_of_day = TIMES_OF_DAY[rng.integers(len(TIMES_OF_DAY))]
    ego = _sample_ego(rng, town, x_range)
    users = _RoadUsers(ego_xy=ego.xy)
    _add_vehicles(rng, town, x_range, ego, users)
    _add_pedestrians(rng, town, x_range, ego, users)
    sun_azimuth = float(rng.uniform(-0.5, 0.5) + _SUN_AZIMUTH[time_of_day])
    scene = Scene(boxes=BoxArray.concat([_static_near(town, ego.xy), users.boxes()]), ground=town,
                  ego_xy=tuple(ego.xy), ego_yaw=float(ego.yaw), ego_speed=ego.speed, weather=weather,
                  time_of_day=time_of_day, lamps=town.lamps, sun_azimuth=sun_azimuth,
                  texture_seed=int(rng.integers(2 ** 31)))
    if weather == "foggy":  # drawn from the texture seed: the scene's generator draws nothing for fog
        scene.visibility_m = round(float(np.random.default_rng(scene.texture_seed).uniform(30, 80)), 2)
    return scene, _scene_meta(spec, index, seed, scene)


# ---- rendering a sample -----------------------------------------------------------------
_PALETTE_LUT = np.zeros((len(CLASS_NAMES), 3), np.uint8)
for _i, _name in enumerate(CLASS_NAMES):
    _PALETTE_LUT[_i] = PALETTE[_name] if _name in PALETTE else EXTRA_PALETTE[_name]


def class_to_palette(cls: np.ndarray) -> np.ndarray:
    """(…) int class ids → (…, 3) uint8 CARLA CityScapes colours."""
    return _PALETTE_LUT[cls]


@dataclass
class Sample:
    rgb: np.ndarray  # (V, H, W, 3) uint8
    events: list  # V structured arrays of events.EVENT_DTYPE
    dvs: np.ndarray  # (V, 2, H, W) uint8, 255 where an event of that polarity occurred
    seg_palette: np.ndarray  # (V, H, W, 3) uint8
    mask: np.ndarray  # (V, 6, H, W) uint8 0/1
    depth_gray: np.ndarray  # (V, H, W) uint8 CARLA log depth
    depth_m: np.ndarray  # (V, H, W) float32 planar depth, 1000 for sky
    meta: dict = field(default_factory=dict)
    linear: np.ndarray | None = None  # (2, V, H, W, 3) frames' exposed linear light, if kept
    rgb_frame1: np.ndarray | None = None  # (V, H, W, 3) uint8 frame 1 (t = 0), where it was captured

    def frames_8bit(self) -> np.ndarray:
        """(2, V, H, W, 3) uint8: frames 1 and 2 as the camera recorded them (CARLA's DVS input)."""
        if self.rgb_frame1 is None:
            raise ValueError("Sample.frames_8bit: frame 1 was not captured in 8 bits "
                             f"(dvs_source {self.meta.get('dvs_source', 'linear')!r}; render with keep_8bit=True)")
        return np.stack([self.rgb_frame1, self.rgb])

    def to_tensors(self) -> dict:
        """The DEVELOPERS.md sample dict: float32 (V, C, H, W) tensors in [0, 1] + meta."""
        import torch

        return {
            "rgb": torch.from_numpy(np.stack([image_to_tensor(view) for view in self.rgb])),
            "dvs": torch.from_numpy(uint8_to_unit(self.dvs)),
            "depth": torch.from_numpy(uint8_to_unit(self.depth_gray[:, None])),
            "seg": torch.from_numpy(self.mask.astype(np.float32)),
            "meta": dict(self.meta),
        }


def _check_dvs_source(dvs_source: str, where: str) -> None:
    if dvs_source not in DVS_SOURCES:
        raise KeyError(f"{where}: unknown dvs_source {dvs_source!r}; valid: {', '.join(DVS_SOURCES)}")


def _settings(degradation: Degradation | None, dvs_source: str | None, where: str) -> Degradation:
    """``resolve_degradation`` after the KeyError check of an explicit ``dvs_source``."""
    if dvs_source is not None:
        _check_dvs_source(dvs_source, where)
    return resolve_degradation(degradation, dvs_source, where=where)


def _camera_for(degradation: Degradation, camera: CameraModel | None) -> CameraModel:
    """The RGB camera: ``camera`` (None: the default one) with the degradation's read noise and
    gain cap where they differ from the defaults; a custom camera and such a change are refused."""
    if not degradation.changes_camera:
        return camera or CameraModel()
    if camera is not None:
        raise ValueError("render_sample: give the read noise / gain cap either by camera or by degradation, "
                         f"not both (degradation {degradation.non_default_fields()})")
    return dataclasses.replace(CameraModel(), read_noise_e=degradation.read_noise, max_gain=degradation.gain_cap)


def _dim_night(frame, scene: Scene, night_light: float) -> None:
    """Scale a night frame's radiance by ``night_light`` in place: the renderer is linear in its
    lights, so this is every light at night (sky, lamps, headlights, emitters, haze) scaled."""
    if scene.time_of_day == "night" and night_light != 1.0:
        frame.linear *= np.float32(night_light)


def _sample_events(degradation: Degradation, frames_8bit: np.ndarray | None, linear: np.ndarray,
                   noise_seed) -> list[np.ndarray]:
    """Per-view events of the degradation's DVS model; threshold noise is drawn from a child of
    the noise seed, apart from the camera's draw (so the RGB image does not change with it)."""
    noise = DVSNoise(degradation.sigma_cp, degradation.sigma_cm, degradation.refractory_ns)
    seed = None if noise.is_ideal else child_seed(noise_seed, DVS_SEED_KEY)
    return events_for_source(degradation.dvs_source, frames_8bit, linear, timestamps_ns=(0, DT_NS),
                             noise=noise, seed=seed)


def render_sample(scene: Scene, meta: dict, *, image_size: int = 128, noise_seed=0,
                  camera: CameraModel | None = None, keep_linear: bool = False,
                  dvs_source: str | None = None, keep_8bit: bool = False,
                  degradation: Degradation | None = None) -> Sample:
    """Render frames 1 and 2 of a scene; RGB/mask/depth from frame 2, DVS from 1 → 2.

    ``dvs_source``: "linear" (events from the exposed linear light, an ideal sensor on the
    scene's light) or "carla" (events from both frames captured in 8 bits
    by the RGB camera's pipeline, CARLA's formula: rgbdvs.synthetic.carla_dvs). Frame 2's
    8-bit capture is the RGB image either way, so the two sources differ in the DVS only.
    None: the degradation's (default "linear"). ``keep_8bit`` keeps frame 1's 8-bit capture
    under "linear" too (always kept for "carla"). ``degradation``: night light, the camera's
    read noise and gain cap, lamp shadows and the DVS model (rgbdvs.synthetic.degradation; None: the defaults);
    its non-default fields are added to the metadata.
    """
    degradation = _settings(degradation, dvs_source, "render_sample")
    dvs_source = degradation.dvs_source
    rig = CameraRig(image_size=image_size)
    camera = _camera_for(degradation, camera)
    rng = np.random.default_rng(noise_seed)
    light = make_lighting(scene.weather, scene.time_of_day, sun_azimuth=scene.sun_azimuth,
                          visibility_m=scene.visibility_m)
    f1 = render_frame(scene, 0.0, rig, lighting=light, rng=rng, lamp_occlusion=degradation.lamp_occlusion)
    f2 = render_frame(scene, DT_S, rig, lighting=light, rng=rng, lamp_occlusion=degradation.lamp_occlusion)
    for frame in (f1, f2):
        _dim_night(frame, scene, degradation.night_light)
    # One exposure for both frames, so that exposure changes make no events.
    gain = camera.gain(f2.linear)
    # Frame 1 reuses frame 2's noise draw: CARLA renders without temporal sensor noise, so a
    # static pixel must not fire; the copy also keeps frame 1's capture out of the RGB image and the rng stream.
    frame1_rng = copy.deepcopy(rng)
    rgb = camera.capture(f2.linear, gain, rng)
    rgb_frame1 = camera.capture(f1.linear, gain, frame1_rng) if (dvs_source == "carla" or keep_8bit) else None
    linear = np.stack([f1.linear * gain, f2.linear * gain])
    frames_8bit = None if rgb_frame1 is None else np.stack([rgb_frame1, rgb])
    events = _sample_events(degradation, frames_8bit, linear, noise_seed)
    dvs = np.stack([rasterize(ev, image_size, image_size) for ev in events])
    palette = class_to_palette(f2.cls)
    mask = np.stack([palette_to_mask(p) for p in palette])
    meta = dict(meta, exposure_gain=round(gain, 4), dvs_source=dvs_source)
    meta |= {k: v for k, v in degradation.non_default_fields().items() if k != "dvs_source"}
    return Sample(rgb=rgb, events=events, dvs=dvs, seg_palette=palette, mask=mask,
                  depth_gray=depth_to_log_gray(f2.depth_m), depth_m=f2.depth_m, meta=meta,
                  linear=linear if keep_linear else None, rgb_frame1=rgb_frame1)


def generate_sample(set_name: str, split: str, index: int, *, seed: int = 0,
                    image_size: int = 128, dvs_source: str | None = None,
                    degradation: Degradation | None = None) -> Sample:
    """Sample `index` of (set, split), generated alone from its own seed.

    ``dvs_source`` / ``degradation``: as render_sample (None: the defaults).
    """
    degradation = _settings(degradation, dvs_source, "generate_sample")
    scene, meta = sample_scene(set_name, split, index, seed=seed)
    noise = sample_seed(set_name, split, index, seed, 1)
    return render_sample(scene, meta, image_size=image_size, noise_seed=noise, degradation=degradation)


def _worker(args):
    set_name, split, index, seed, image_size, degradation = args
    return generate_sample(set_name, split, index, seed=seed, image_size=image_size, degradation=degradation)


def generate_split(set_name: str, split: str, indices, *, seed: int = 0, image_size: int = 128,
                   workers: int | None = None, progress: bool = True, chunksize: int = 4,
                   dvs_source: str | None = None, degradation: Degradation | None = None):
    """Yield the samples of `indices` in order, generated by a Pool of `workers` processes
    (None: all cores, 0 or 1: this process). Prints samples/s at the end.
    ``dvs_source`` / ``degradation``: as render_sample (None: the defaults)."""
    degradation = _settings(degradation, dvs_source, "generate_split")
    jobs = [(set_name, split, int(i), seed, image_size, degradation) for i in indices]
    yield from run_jobs(_worker, jobs, desc=f"set {set_name} {split}", workers=workers, progress=progress,
                        chunksize=chunksize)


def run_jobs(worker, jobs: list, *, desc: str, workers: int | None, progress: bool, chunksize: int = 4):
    """Yield ``worker(job)`` for each job in order, by a Pool of ``workers`` processes (None: all
    cores, 0 or 1: this process); prints samples/s at the end."""
    from tqdm import tqdm

    workers = (os.cpu_count() or 1) if workers is None else workers
    start = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress, unit="sample")
    if workers <= 1:
        for job in jobs:
            yield worker(job)
            bar.update()
    else:
        import multiprocessing as mp

        with mp.get_context("spawn" if os.name == "nt" else "fork").Pool(workers) as pool:
            for s in pool.imap(worker, jobs, chunksize=chunksize):
                yield s
                bar.update()
    bar.close()
    dt = time.perf_counter() - start
    if progress and jobs:
        print(f"{desc}: {len(jobs)} samples in {dt:.1f} s = {len(jobs) / dt:.2f} samples/s "
              f"({workers} worker{'s' if workers != 1 else ''})")
