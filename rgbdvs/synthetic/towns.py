"""Two procedural towns standing in for CARLA's town01 and town02.

A town is a `size_m` × `size_m` square crossed by straight two-way roads running
north–south (at x = xs[i]) and east–west (y = ys[j]); the spacing between roads (block
size) is drawn per gap, so the grid is irregular. Each road has a dashed centre line,
optional zebra crossings and sidewalks; blocks hold buildings along their edges (with
windows), trees, and poles (street lamps and sign poles) along the sidewalks. The layout
depends only on the town's own config and seed, never on the dataset seed: a town is a
fixed map, as in CARLA.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from rgbdvs.synthetic.render import hash01
from rgbdvs.synthetic.scene import CLASS_ID, TEXTURE_PLAIN, TEXTURE_WINDOWS, BoxArray


@dataclass(frozen=True)
class TownConfig:
    name: str
    seed: int
    size_m: float = 600.0
    block_m: tuple[float, float] = (70.0, 110.0)  # distance between parallel roads
    road_width_m: float = 9.0
    sidewalk_m: float = 3.0
    building_height_m: tuple[float, float] = (8.0, 30.0)
    building_front_m: tuple[float, float] = (10.0, 26.0)  # along the street
    building_gap_m: tuple[float, float] = (0.0, 6.0)
    building_fill: float = 0.85  # chance a building slot is used
    pole_spacing_m: float = 22.0
    lamp_fraction: float = 0.6  # poles that are street lamps (the rest are sign poles)
    tree_spacing_m: float = 40.0
    crosswalks: bool = True
    road_albedo: tuple[float, float, float] = (0.10, 0.10, 0.11)
    sidewalk_albedo: tuple[float, float, float] = (0.36, 0.33, 0.30)
    grass_albedo: tuple[float, float, float] = (0.10, 0.20, 0.06)
    line_albedo: tuple[float, float, float] = (0.75, 0.75, 0.72)
    building_palette: tuple[tuple[float, float, float], ...] = (
        (0.45, 0.22, 0.16), (0.55, 0.30, 0.20), (0.35, 0.33, 0.30), (0.60, 0.55, 0.45))


TOWNS = {
    # Larger blocks, wide roads, tall brick-coloured buildings, many lamps.
    "town01": TownConfig(name="town01", seed=101),
    # Small blocks, narrow roads, low pale houses, fewer poles, more trees, no zebras.
    "town02": TownConfig(
        name="town02", seed=202, block_m=(45.0, 70.0), road_width_m=7.0, sidewalk_m=2.2,
        building_height_m=(4.0, 12.0), building_front_m=(7.0, 15.0), building_gap_m=(1.0, 8.0),
        building_fill=0.75, pole_spacing_m=32.0, lamp_fraction=0.8, tree_spacing_m=14.0,
        crosswalks=False, road_albedo=(0.13, 0.12, 0.12), sidewalk_albedo=(0.42, 0.42, 0.40),
        grass_albedo=(0.13, 0.19, 0.07), line_albedo=(0.70, 0.62, 0.20),
        building_palette=((0.70, 0.66, 0.55), (0.62, 0.60, 0.62), (0.55, 0.45, 0.35),
                          (0.75, 0.72, 0.70))),
}


def _nearest(coords: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Signed offset of each v from the nearest value in sorted `coords`."""
    i = np.clip(np.searchsorted(coords, v), 1, len(coords) - 1)
    lo, hi = coords[i - 1], coords[i]
    return np.where(v - lo < hi - v, v - lo, v - hi)


class Town:
    """The fixed layout of one town: road positions, static boxes, lamp bulbs."""

    def __init__(self, cfg: TownConfig):
        self.cfg = cfg
        rng = np.random.default_rng(cfg.seed)
        self.xs = self._road_coords(rng)
        self.ys = self._road_coords(rng)
        self.half_road = cfg.road_width_m / 2
        self.curb = self.half_road + cfg.sidewalk_m
        boxes, lamps = self._static(rng)
        self.static = boxes
        self.lamps = lamps

    def _road_coords(self, rng: np.random.Generator) -> np.ndarray:
        c, out = 25.0, []
        while c < self.cfg.size_m - 25.0:
            out.append(c)
            c += rng.uniform(*self.cfg.block_m)
        return np.array(out)

    # ---- ground -----------------------------------------------------------------------
    def shade(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        inside = (x > 0) & (x < cfg.size_m) & (y > 0) & (y < cfg.size_m)
        dx, dy = np.abs(_nearest(self.xs, x)), np.abs(_nearest(self.ys, y))
        road_x, road_y = inside & (dx < self.half_road), inside & (dy < self.half_road)
        road = road_x | road_y
        side = inside & ~road & ((dx < self.curb) | (dy < self.curb))
        # Dashed centre lines, stopped short of the crossing road's sidewalks.
        line = ((road_x & (dx < 0.13) & (dy > self.curb) & (np.mod(y, 6.0) < 3.0))
                | (road_y & (dy < 0.13) & (dx > self.curb) & (np.mod(x, 6.0) < 3.0)))
        if cfg.crosswalks:
            zebra_band = (dy > self.curb + 0.5) & (dy < self.curb + 3.5)
            line |= road_x & ~road_y & zebra_band & (dx < self.half_road - 0.4) & (np.mod(x, 1.2) < 0.6)
            zebra_band = (dx > self.curb + 0.5) & (dx < self.curb + 3.5)
            line |= road_y & ~road_x & zebra_band & (dy < self.half_road - 0.4) & (np.mod(y, 1.2) < 0.6)
        cls = np.full(x.shape, CLASS_ID["terrain"], np.int16)
        albedo = np.empty(x.shape + (3,), np.float32)
        albedo[:] = cfg.grass_albedo
        cls[side], albedo[side] = CLASS_ID["sidewalk"], cfg.sidewalk_albedo
        cls[road], albedo[road] = CLASS_ID["road"], cfg.road_albedo
        cls[line], albedo[line] = CLASS_ID["road_line"], cfg.line_albedo
        # Half-metre cells of ±15 % brightness: texture the DVS sees when the ego moves.
        tex = 0.85 + 0.3 * hash01(np.floor(x * 2), np.floor(y * 2), cfg.seed)
        return cls, albedo * tex[:, None].astype(np.float32)

    # ---- static objects ---------------------------------------------------------------
    def _static(self, rng: np.random.Generator) -> tuple[BoxArray, np.ndarray]:
        cfg = self.cfg
        rows: list[tuple] = []  # (cx, cy, z0, L, W, H, yaw, cls, albedo, texture, emission)
        lamps: list[tuple[float, float, float]] = []
        edges_x = np.concatenate([[0.0], self.xs, [cfg.size_m]])
        edges_y = np.concatenate([[0.0], self.ys, [cfg.size_m]])
        for i in range(len(edges_x) - 1):
            for j in range(len(edges_y) - 1):
                x0 = edges_x[i] + (self.curb if i > 0 else 0.0) + 1.0
                x1 = edges_x[i + 1] - (self.curb if i + 1 < len(edges_x) - 1 else 0.0) - 1.0
                y0 = edges_y[j] + (self.curb if j > 0 else 0.0) + 1.0
                y1 = edges_y[j + 1] - (self.curb if j + 1 < len(edges_y) - 1 else 0.0) - 1.0
                if x1 - x0 > 8 and y1 - y0 > 8:
                    self._block(rng, x0, x1, y0, y1, rows)
        self._poles_and_trees(rng, rows, lamps)
        a = np.array([r[:7] for r in rows], dtype=np.float64)
        boxes = BoxArray(
            center=np.stack([a[:, 0], a[:, 1], a[:, 2] + a[:, 5] / 2], 1), half=a[:, 3:6] / 2,
            yaw=a[:, 6], cls=np.array([r[7] for r in rows], np.int16),
            albedo=np.array([r[8] for r in rows], np.float32), velocity=np.zeros((len(rows), 2)),
            texture=np.array([r[9] for r in rows], np.int8),
            emission=np.array([r[10] for r in rows], np.float32))
        return boxes, np.array(lamps, dtype=np.float64).reshape(-1, 3)

    def _block(self, rng, x0, x1, y0, y1, rows) -> None:
        """Buildings along the four edges of a block, facing the streets."""
        cfg = self.cfg
        depth_max = min(18.0, (min(x1 - x0, y1 - y0)) / 2 - 1.0)
        if depth_max < 4:
            return
        # Each edge: (start, end, fixed coordinate, inward sign, along-x?)
        for a0, a1, fixed, inward, along_x in ((x0, x1, y0, 1, True), (x0, x1, y1, -1, True),
                                                (y0, y1, x0, 1, False), (y0, y1, x1, -1, False)):
            s = a0 + rng.uniform(*cfg.building_gap_m)
            while s < a1 - 5:
                front = min(rng.uniform(*cfg.building_front_m), a1 - s)
                depth = rng.uniform(6.0, max(6.5, depth_max))
                height = rng.uniform(*cfg.building_height_m)
                setback = rng.uniform(0.0, 3.0)
                if rng.random() < cfg.building_fill and front > 4:
                    mid = s + front / 2
                    off = fixed + inward * (setback + depth / 2)
                    cx, cy = (mid, off) if along_x else (off, mid)
                    L, W = (front, depth) if along_x else (depth, front)
                    colour = np.array(cfg.building_palette[rng.integers(len(cfg.building_palette))])
                    colour = colour * rng.uniform(0.8, 1.15)
                    rows.append((cx, cy, 0.0, L, W, height, 0.0, CLASS_ID["building"], colour,
                                 TEXTURE_WINDOWS, (0, 0, 0)))
                s += front + rng.uniform(*cfg.building_gap_m)

    def _poles_and_trees(self, rng, rows, lamps) -> None:
        """Poles on the sidewalks' outer edge along every road; trees on the inner edge."""
        cfg = self.cfg
        pole_off = self.half_road + 0.5
        for roads, along_x in ((self.xs, False), (self.ys, True)):
            for c in roads:
                for side in (-1, 1):
                    for spacing, kind in ((cfg.pole_spacing_m, "pole"), (cfg.tree_spacing_m, "tree")):
                        s = rng.uniform(0, spacing)
                        while s < cfg.size_m:
                            a, s = s, s + spacing * rng.uniform(0.7, 1.3)
                            near_cross = np.abs(_nearest(self.xs if along_x else self.ys, np.array([a])))[0]
                            if near_cross < self.curb + 1.0:
                                continue  # keep intersections clear
                            off = c + side * (pole_off if kind == "pole" else self.curb - 0.6)
                            x, y = (a, off) if along_x else (off, a)
                            if kind == "tree":
                                self._tree(rng, x, y, rows)
                            else:
                                self._pole(rng, x, y, -side, along_x, rows, lamps)

    def _pole(self, rng, x, y, toward_road, along_x, rows, lamps) -> None:
        grey = (0.30, 0.30, 0.32)
        if rng.random() < self.cfg.lamp_fraction:
            h = rng.uniform(6.0, 8.0)
            rows.append((x, y, 0.0, 0.22, 0.22, h, 0.0, CLASS_ID["pole"], grey, TEXTURE_PLAIN, (0, 0, 0)))
            # Lamp head: an arm reaching 1.5 m over the road, glowing at night.
            hx, hy = (x, y + toward_road * 0.9) if along_x else (x + toward_road * 0.9, y)
            L, W = (0.35, 1.8) if along_x else (1.8, 0.35)
            rows.append((hx, hy, h - 0.25, L, W, 0.25, 0.0, CLASS_ID["pole"], grey, TEXTURE_PLAIN,
                         (2.5, 2.1, 1.4)))
            bx, by = (x, y + toward_road * 1.5) if along_x else (x + toward_road * 1.5, y)
            lamps.append((bx, by, h - 0.45))
        else:
            h = rng.uniform(2.5, 3.5)
            rows.append((x, y, 0.0, 0.12, 0.12, h, 0.0, CLASS_ID["pole"], grey, TEXTURE_PLAIN, (0, 0, 0)))
            rows.append((x, y, h - 0.7, 0.08, 0.7, 0.7, rng.uniform(0, np.pi), CLASS_ID["pole"],
                         (0.5, 0.5, 0.55), TEXTURE_PLAIN, (0, 0, 0)))

    def _tree(self, rng, x, y, rows) -> None:
        h = rng.uniform(2.0, 3.5)
        r = rng.uniform(1.5, 3.0)
        rows.append((x, y, 0.0, 0.35, 0.35, h, 0.0, CLASS_ID["vegetation"], (0.18, 0.12, 0.08),
                     TEXTURE_PLAIN, (0, 0, 0)))
        g = np.array((0.08, 0.18, 0.05)) * rng.uniform(0.7, 1.3)
        rows.append((x, y, h, r, r, r * rng.uniform(0.8, 1.3), rng.uniform(0, np.pi / 2),
                     CLASS_ID["vegetation"], g, TEXTURE_PLAIN, (0, 0, 0)))

    def near(self, xy: np.ndarray, radius: float) -> BoxArray:
        """Static boxes whose footprint comes within `radius` of xy."""
        c = self.static.center
        reach = np.hypot(self.static.half[:, 0], self.static.half[:, 1])
        keep = np.hypot(c[:, 0] - xy[0], c[:, 1] - xy[1]) - reach < radius
        return self.static.take(np.flatnonzero(keep))


@lru_cache(maxsize=None)
def get_town(name: str) -> Town:
    if name not in TOWNS:
        raise ValueError(f"get_town: unknown town {name!r}, expected one of {tuple(TOWNS)}")
    return Town(TOWNS[name])
