"""Vectorised ray casting of a Scene through the 4-camera rig.

For each frame: project every box into every view to find the pixel rectangle it can
cover, build the (ray, box) pairs inside those rectangles, run the slab test on all pairs
at once, keep the nearest hit per ray, then intersect the ground plane. Shading is
Lambertian under sun + sky + local lights, with haze, rain streaks and emissive lights.
Depth is CARLA's planar depth (see camera.py); the sky is at 1000 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbdvs.synthetic.camera import CameraRig
from rgbdvs.synthetic.lighting import Lighting, make_lighting
from rgbdvs.synthetic.scene import CLASS_ID, TEXTURE_VEHICLE, TEXTURE_WINDOWS, BoxArray, Scene
from rgbdvs.synthetic.scene import rotate_z as _rot_z
from rgbdvs.synthetic.shadows import SURFACE_OFFSET_M, segments_blocked

SKY_DEPTH_M = 1000.0
_NEAR = 0.05
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


@dataclass
class Frame:
    """One rendered time step of all four views (VIEWS order)."""

    linear: np.ndarray  # (V, H, W, 3) float32 scene radiance, unclipped, ≥ 0
    depth_m: np.ndarray  # (V, H, W) float32 planar depth, SKY_DEPTH_M for sky
    cls: np.ndarray  # (V, H, W) int16 class id (scene.CLASS_NAMES)


_EDGES = np.array([(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1])


def _pixel_rects(boxes: BoxArray, origin: np.ndarray, ego_yaw: float, rig: CameraRig) -> np.ndarray:
    """(V, B, 4) int rectangles (u0, u1, v0, v1), half-open, each box can cover in each view.

    The box is clipped against the near plane first (edges crossing it contribute their
    crossing point), so a building beside the car does not claim the whole image.
    """
    n, f = rig.image_size, rig.focal_px
    corners = boxes.center[:, None] + _rot_z(_CORNERS * boxes.half[:, None], boxes.yaw[:, None])
    cam = rig.project(corners, ego_yaw, origin)  # (V, B, 8, 3)
    a, b = cam[..., _EDGES[:, 0], :], cam[..., _EDGES[:, 1], :]  # (V, B, 12, 3)
    za, zb = a[..., 2], b[..., 2]
    cross = (za < _NEAR) != (zb < _NEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(cross, (_NEAR - za) / (zb - za), 0.0)
    pts = np.concatenate([cam, a + s[..., None] * (b - a)], axis=-2)  # (V, B, 20, 3)
    ok = np.concatenate([cam[..., 2] >= _NEAR, cross], axis=-1)
    zs = np.maximum(pts[..., 2], _NEAR)
    u = np.clip(f * pts[..., 0] / zs + n / 2, -1.0, n + 1.0)
    v = np.clip(f * pts[..., 1] / zs + n / 2, -1.0, n + 1.0)
    big = float(n + 2)
    rect = np.stack([np.floor(np.where(ok, u, big).min(-1)), np.ceil(np.where(ok, u, -big).max(-1)),
                     np.floor(np.where(ok, v, big).min(-1)), np.ceil(np.where(ok, v, -big).max(-1))], -1)
    rect = np.clip(rect, 0, n).astype(np.int64)
    rect[~ok.any(-1)] = 0  # wholly behind the camera
    return rect


def cast(boxes: BoxArray, origin: np.ndarray, dirs: np.ndarray, ego_yaw: float,
         rig: CameraRig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest box hit per ray: planar depth t (V, N) (inf: none), box index, face code.

    Face code = 2·axis + (1 if the hit face's outward normal is +axis else 0).
    """
    V, N, _ = dirs.shape
    n = rig.image_size
    t_best = np.full(V * N, np.inf)
    box_best = np.full(V * N, -1, np.int64)
    face_best = np.zeros(V * N, np.int8)
    if len(boxes) == 0:
        return t_best.reshape(V, N), box_best.reshape(V, N), face_best.reshape(V, N)
    rect = _pixel_rects(boxes, origin, ego_yaw, rig).reshape(-1, 4)  # (V·B, 4)
    w, h = rect[:, 1] - rect[:, 0], rect[:, 3] - rect[:, 2]
    count = np.where((w > 0) & (h > 0), w * h, 0)
    total = int(count.sum())
    if total == 0:
        return t_best.reshape(V, N), box_best.reshape(V, N), face_best.reshape(V, N)
    vb = np.repeat(np.arange(len(rect)), count)  # which (view, box) each pair belongs to
    k = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    wv = w[vb]
    row, col = rect[vb, 2] + k // wv, rect[vb, 0] + k % wv
    view, box = vb // len(boxes), vb % len(boxes)
    ray = view * N + row * n + col
    # Slab test in each box's own frame.
    yaw = -boxes.yaw[box]
    d = _rot_z(dirs.reshape(-1, 3)[ray], yaw)
    o = _rot_z(origin[None] - boxes.center[box], yaw)
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    inv = 1.0 / d
    half = boxes.half[box]
    t1, t2 = (-half - o) * inv, (half - o) * inv
    tn = np.minimum(t1, t2)
    tnear, tfar = tn.max(1), np.maximum(t1, t2).min(1)
    hit = (tfar >= tnear) & (tnear > _NEAR)
    ray, box, tnear, tn, d = ray[hit], box[hit], tnear[hit], tn[hit], d[hit]
    np.minimum.at(t_best, ray, tnear)
    win = tnear == t_best[ray]
    axis = tn[win].argmax(1)
    sign_pos = d[win][np.arange(win.sum()), axis] < 0  # entering through the + face
    box_best[ray[win]] = box[win]
    face_best[ray[win]] = (2 * axis + sign_pos).astype(np.int8)
    return t_best.reshape(V, N), box_best.reshape(V, N), face_best.reshape(V, N)


def hash01(*ints: np.ndarray) -> np.ndarray:
    """Cheap deterministic per-cell pseudo-random numbers in [0, 1) from integer arrays."""
    h = np.zeros(np.broadcast(*ints).shape, np.uint64)
    for i, a in enumerate(ints):
        h ^= (np.asarray(a).astype(np.int64).astype(np.uint64) + np.uint64(0x9E3779B9 + i)) * np.uint64(0x85EBCA6B)
        h ^= h >> np.uint64(13)
        h *= np.uint64(0xC2B2AE35)
        h ^= h >> np.uint64(16)
    return (h & np.uint64(0xFFFFFF)).astype(np.float64) / float(0x1000000)


def _local_lights(scene: Scene, boxes: BoxArray, ego: np.ndarray, light: Lighting, t: float):
    """Point lamps (M,3) and headlight spots (K, 3) positions + (K, 3) directions near the ego."""
    lamps = scene.lamps
    if len(lamps):
        lamps = lamps[np.hypot(lamps[:, 0] - ego[0], lamps[:, 1] - ego[1]) < 60.0]
    veh = np.flatnonzero((boxes.texture == TEXTURE_VEHICLE)
                         & (np.hypot(boxes.center[:, 0] - ego[0], boxes.center[:, 1] - ego[1]) < 60.0))
    fwd = np.stack([np.cos(boxes.yaw[veh]), np.sin(boxes.yaw[veh]), np.full(len(veh), -0.1)], 1)
    pos = boxes.center[veh] + fwd * np.array([1, 1, 0]) * (boxes.half[veh, :1] + 0.05)
    pos[:, 2] = 0.65
    if scene.ego_headlights:
        c, s = np.cos(scene.ego_yaw), np.sin(scene.ego_yaw)
        pos = np.vstack([pos, [ego[0] + 2.3 * c, ego[1] + 2.3 * s, 0.65]])
        fwd = np.vstack([fwd, [c, s, -0.1]])
    fwd = fwd / np.linalg.norm(fwd, axis=1, keepdims=True)
    return lamps, pos, fwd


def _first_surface(origin: np.ndarray, d: np.ndarray, t: np.ndarray, box_id: np.ndarray):
    """Flat (M,) ray hits with the ground plane z = 0 added where nothing nearer was hit.

    Returns planar depth t, box index (-1: none), and the sky / box / ground masks.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(d[:, 2] < -1e-9, -origin[2] / d[:, 2], np.inf)
    on_ground = tg < t
    t = np.where(on_ground, tg, t)
    box_id = np.where(on_ground, -1, box_id)
    sky = ~(t <= SKY_DEPTH_M)  # also catches inf: rays that hit nothing
    return t, box_id, sky, (box_id >= 0) & ~sky, on_ground & ~sky


@dataclass
class _BoxHits:
    """The rays that hit a box, as flat (K,) arrays, in the hit box's own frame."""

    box: np.ndarray  # (K,) box index
    face: np.ndarray  # (K,) face code, 2·axis + (1 if the outward normal is +axis)
    axis: np.ndarray  # (K,) axis of the hit face (0: x along the box's yaw, 2: z)
    positive: np.ndarray  # (K,) bool, the face's outward normal is +axis
    local: np.ndarray  # (K, 3) hit point relative to the box centre, box frame
    half: np.ndarray  # (K, 3) the box's half extents
    height: np.ndarray  # (K,) hit height above the box's bottom

    @classmethod
    def at(cls, boxes: BoxArray, box: np.ndarray, face: np.ndarray, points: np.ndarray) -> "_BoxHits":
        local = _rot_z(points - boxes.center[box], -boxes.yaw[box])  # (K, 3)
        half = boxes.half[box]
        return cls(box=box, face=face, axis=face // 2, positive=face % 2 == 1, local=local,
                   half=half, height=local[:, 2] + half[:, 2])

    def normal(self, boxes: BoxArray) -> np.ndarray:
        """(K, 3) world-frame outward normals of the hit faces."""
        n_loc = np.zeros((len(self.box), 3))
        n_loc[np.arange(len(self.box)), self.axis] = np.where(self.positive, 1.0, -1.0)
        return _rot_z(n_loc, boxes.yaw[self.box])


def _windows(hits: _BoxHits, boxes: BoxArray, texture_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Building windows on the vertical faces: (K,) masks of window pixels and of lit ones.

    Windows are cells of a 4 m x 3.5 m grid along each wall; a fifth of them (by a hash of
    box, cell and face, so the same windows stay lit from frame to frame) are lit at night.
    """
    k = np.arange(len(hits.box))
    on_wall = (boxes.texture[hits.box] == TEXTURE_WINDOWS) & (hits.axis < 2)
    if not on_wall.any():
        return on_wall, on_wall
    other = np.where(hits.axis == 0, 1, 0)  # the wall's horizontal axis
    u = hits.local[k, other] + hits.half[k, other]  # metres along the wall
    zb = hits.height
    um, zm = np.mod(u, 4.0), np.mod(zb, 3.5)
    win = (on_wall & (um > 1.2) & (um < 2.8) & (zm > 1.2) & (zm < 2.6) & (zb > 1.0)
           & (zb < 2 * hits.half[:, 2] - 0.8) & (u > 1.0) & (u < 2 * hits.half[k, other] - 1.0))
    lit = win & (hash01(hits.box, np.floor(u / 4), np.floor(zb / 3.5), hits.face, texture_seed) < 0.2)
    return win, lit


def _vehicle_lamps(hits: _BoxHits, boxes: BoxArray) -> tuple[np.ndarray, np.ndarray]:
    """(K,) masks of head-lamp (front face) and tail-lamp (back face) pixels of vehicles."""
    on_end = (boxes.texture[hits.box] == TEXTURE_VEHICLE) & (hits.axis == 0)
    if not on_end.any():
        return on_end, on_end
    across, zb, half = np.abs(hits.local[:, 1]), hits.height, hits.half
    lamp = on_end & (across > half[:, 1] - 0.55) & (across < half[:, 1] - 0.1) & (zb > 0.25) & (zb < 0.55)
    return lamp & hits.positive, lamp & ~hits.positive


def _box_materials(hits: _BoxHits, boxes: BoxArray, light: Lighting, texture_seed: int):
    """(K, 3) float32 albedo and emission of box hits: base paint, windows, vehicle lamps."""
    albedo = boxes.albedo[hits.box].copy()
    emission = np.zeros((len(hits.box), 3), np.float32)
    win, lit = _windows(hits, boxes, texture_seed)
    albedo[win] = (0.04, 0.05, 0.07)
    head, tail = _vehicle_lamps(hits, boxes)
    albedo[head], albedo[tail] = (0.8, 0.8, 0.8), (0.5, 0.05, 0.05)
    if light.lights_on:
        emission[lit] = (0.15, 0.12, 0.08)
        emission[head], emission[tail] = (3.0, 3.0, 2.7), (1.5, 0.05, 0.05)
        emission += boxes.emission[hits.box]
    return albedo, emission


def _point_light(points: np.ndarray, normal: np.ndarray, position: np.ndarray, intensity: float,
                 spot: np.ndarray | None, light: Lighting) -> np.ndarray:
    """(K,) irradiance of one light at (K, 3) points: cosine law, 1/(d² + 1) falloff.

    A street lamp (``spot`` None) is shielded: its light goes down, cos² from the nadir;
    a headlight shines into a cone around ``spot``, squared linear ramp to the outer cosine.
    """
    lv = position - points  # (K, 3) towards the light
    d2 = np.einsum("ij,ij->i", lv, lv)
    inv = 1.0 / np.sqrt(d2 + 1e-9)
    cosn = np.maximum(np.einsum("ij,ij->i", normal, lv) * inv, 0.0)
    fall = intensity * cosn / (d2 + 1.0)
    if spot is None:
        return fall * np.clip(lv[:, 2] * inv, 0.0, 1.0) ** 2
    cosang = -(lv @ spot) * inv
    cone = np.clip((cosang - light.headlight_cos_outer) / (1 - light.headlight_cos_outer), 0, 1)
    return fall * cone * cone


def _unshadowed(irr: np.ndarray, points: np.ndarray, normal: np.ndarray, position: np.ndarray,
                occluders: BoxArray | None) -> np.ndarray:
    """(K,) irradiance of one local light with the points it cannot see set to 0 (``occluders``
    None: no shadows, ``irr`` itself). Only points it lights are tested."""
    if occluders is None:
        return irr
    lit = np.flatnonzero(irr > 0)
    blocked = segments_blocked(points[lit] + SURFACE_OFFSET_M * normal[lit], position, occluders)
    out = irr.copy()
    out[lit[blocked]] = 0.0
    return out


def _irradiance(normal: np.ndarray, points: np.ndarray, light: Lighting,
                local: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                occluders: BoxArray | None = None) -> np.ndarray:
    """(K, 3) irradiance at surface points: sun + sky, then each lamp and headlight in turn.

    ``local`` is ``_local_lights``' (lamps, headlight positions, headlight directions), or
    None when the lights are off. ``occluders``: the boxes that shadow the local lights
    (None: they light through everything).
    """
    # Hemispherical sky: walls see half the sky of a roof.
    irr = np.maximum(normal @ light.sun_dir, 0.0)[:, None] * light.sun_rgb \
        + (0.6 + 0.4 * normal[:, 2:3]) * light.sky_rgb
    if local is None:
        return irr
    lamps, head_pos, head_dir = local
    for position in lamps:
        lamp = _point_light(points, normal, position, light.lamp_intensity, None, light)
        irr += _unshadowed(lamp, points, normal, position, occluders)[:, None] * np.asarray(light.lamp_rgb)
    for position, spot in zip(head_pos, head_dir):
        beam = _point_light(points, normal, position, light.headlight_intensity, spot, light)
        irr += _unshadowed(beam, points, normal, position, occluders)[:, None] * np.asarray((1.0, 0.95, 0.85))
    return irr


def _sky_and_haze(rad: np.ndarray, d: np.ndarray, t: np.ndarray, sky: np.ndarray,
                  light: Lighting) -> np.ndarray:
    """Fill sky rays of (M, 3) radiance ``rad`` in place, then fog over each ray's range."""
    # Sky: a little brighter toward the horizon.
    ds = d[sky] / np.linalg.norm(d[sky], axis=1, keepdims=True)
    rad[sky] = light.sky_radiance * (1.25 - 0.5 * np.clip(ds[:, 2:3], 0, 1))
    # Haze over the Euclidean range of each hit (t is planar depth along the unnormalised ray).
    rng_m = np.where(sky, SKY_DEPTH_M, t) * np.linalg.norm(d, axis=1)
    keep = np.exp(-rng_m / light.visibility_m)[:, None]
    return rad * keep + light.fog_rgb * (1.0 - keep)


def _shade(scene: Scene, boxes: BoxArray, light: Lighting, origin: np.ndarray, dirs: np.ndarray,
           t: np.ndarray, box_id: np.ndarray, face: np.ndarray, ego: np.ndarray, time_s: float,
           lamp_occlusion: bool = False):
    """Flat arrays over all M rays → (M, 3) linear radiance, (M,) class ids, (M,) depth."""
    d = dirs.reshape(-1, 3)  # (M, 3)
    t, box_id, sky, is_box, is_ground = _first_surface(origin, d, t.ravel(), box_id.ravel())
    M = len(t)
    cls = np.full(M, CLASS_ID["sky"], np.int16)
    albedo = np.zeros((M, 3), np.float32)
    emission = np.zeros((M, 3), np.float32)
    normal = np.zeros((M, 3))
    normal[:, 2] = 1.0  # the ground's
    p = origin[None] + np.where(sky, 0.0, t)[:, None] * d  # (M, 3) hit points

    gi = np.flatnonzero(is_ground)
    if len(gi):
        cls[gi], albedo[gi] = scene.ground.shade(p[gi, 0], p[gi, 1])
    bi = np.flatnonzero(is_box)
    if len(bi):
        hits = _BoxHits.at(boxes, box_id[bi], face.ravel()[bi], p[bi])
        cls[bi] = boxes.cls[hits.box]
        normal[bi] = hits.normal(boxes)
        albedo[bi], emission[bi] = _box_materials(hits, boxes, light, scene.texture_seed)

    hit = ~sky
    local = _local_lights(scene, boxes, ego, light, time_s) if light.lights_on else None
    irr = _irradiance(normal[hit], p[hit], light, local, boxes if lamp_occlusion else None)
    rad = np.zeros((M, 3))
    rad[hit] = albedo[hit] * irr + emission[hit]
    rad = _sky_and_haze(rad, d, t, sky, light)
    depth = np.where(sky, SKY_DEPTH_M, t)
    return rad.astype(np.float32), cls, depth.astype(np.float32)


def _rain_streaks(linear: np.ndarray, light: Lighting, rng: np.random.Generator) -> None:
    """Add short bright slanted streaks in place: (V, H, W, 3) float32."""
    V, H, W, _ = linear.shape
    n = max(1, int(0.004 * H * W))
    length = max(2, H // 20)
    level = float(np.mean(light.sky_rgb)) * 0.45 + (0.004 if light.lights_on else 0.0)
    for v in range(V):
        x0, y0 = rng.uniform(0, W, n), rng.uniform(-length, H, n)
        a = rng.uniform(0.1, 1.0, n) * level
        s = np.arange(length)
        xs = np.round(x0[:, None] + 0.25 * s).astype(int).ravel()
        ys = np.round(y0[:, None] + s).astype(int).ravel()
        ok = (xs >= 0) & (xs < W) & (ys >= 0) & (ys < H)
        np.add.at(linear[v], (ys[ok], xs[ok]), np.repeat(a, length)[ok][:, None])


def render_frame(scene: Scene, time_s: float, rig: CameraRig, *, lighting: Lighting | None = None,
                 rng: np.random.Generator | None = None, lamp_occlusion: bool = False) -> Frame:
    """Render all four views of `scene` at time `time_s` (seconds).

    ``lamp_occlusion``: street lamps and headlights cast the boxes' shadows (off, the default:
    they light through everything).
    """
    light = lighting or make_lighting(scene.weather, scene.time_of_day, sun_azimuth=scene.sun_azimuth)
    boxes = scene.boxes.at(time_s)
    ego = scene.ego_at(time_s)
    origin = np.array([ego[0], ego[1], rig.height_m])
    dirs = rig.rays(scene.ego_yaw)
    t, box_id, face = cast(boxes, origin, dirs, scene.ego_yaw, rig)
    rad, cls, depth = _shade(scene, boxes, light, origin, dirs, t, box_id, face, ego, time_s, lamp_occlusion)
    V, n = dirs.shape[0], rig.image_size
    linear = rad.reshape(V, n, n, 3)
    if light.rain:
        _rain_streaks(linear, light, rng if rng is not None else np.random.default_rng(scene.texture_seed))
    return Frame(linear=linear, depth_m=depth.reshape(V, n, n), cls=cls.reshape(V, n, n))
