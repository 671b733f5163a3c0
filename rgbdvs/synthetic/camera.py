"""The ego car's camera rig (4 pinhole cameras) and the RGB camera's imaging pipeline.

Rig: every camera sits at the same roof point, 90° horizontal field of view, square
images, pitched 20° down (SPEC "Data": our reading of the paper's θ = 20°), yawed 0°,
+90°, −90°, 180° from the car's heading for front, left, right, back.

Ray directions are returned with a forward component of exactly 1 in camera coordinates,
so the ray parameter t of a hit *is* CARLA's depth: the planar distance along the
camera's optical axis (CARLA depth cameras store that, not the Euclidean range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbdvs.constants import VIEWS
from rgbdvs.synthetic.degradation import DEFAULT_GAIN_CAP, DEFAULT_READ_NOISE_E, MIN_GAIN

VIEW_YAW = {"front": 0.0, "left": np.pi / 2, "right": -np.pi / 2, "back": np.pi}


@dataclass(frozen=True)
class CameraRig:
    image_size: int = 128
    fov_deg: float = 90.0  # horizontal = vertical, images are square
    pitch_deg: float = 20.0  # downward
    height_m: float = 1.8

    def __post_init__(self) -> None:
        if self.image_size < 4:
            raise ValueError(f"CameraRig.image_size must be ≥ 4, got {self.image_size}")
        if not 0 < self.fov_deg < 180:
            raise ValueError(f"CameraRig.fov_deg must lie in (0, 180), got {self.fov_deg}")

    @property
    def focal_px(self) -> float:
        return self.image_size / 2 / np.tan(np.radians(self.fov_deg) / 2)

    def axes(self, yaw: float) -> np.ndarray:
        """(3, 3) rows right, down, forward in world coordinates for a camera yawed `yaw`."""
        th = np.radians(self.pitch_deg)
        c, s = np.cos(yaw), np.sin(yaw)
        forward = np.array([np.cos(th) * c, np.cos(th) * s, -np.sin(th)])
        right = np.array([s, -c, 0.0])
        down = -np.array([np.sin(th) * c, np.sin(th) * s, np.cos(th)])
        return np.stack([right, down, forward])

    def pixel_coords(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates (x right, y down) of pixel centres, each (H, W)."""
        n = self.image_size
        u = (np.arange(n) + 0.5 - n / 2) / self.focal_px
        return np.meshgrid(u, u)  # x varies along columns, y along rows

    def rays(self, ego_yaw: float) -> np.ndarray:
        """(V, H·W, 3) world ray directions (forward component 1) for the views in VIEWS order."""
        x, y = self.pixel_coords()
        cam = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)  # (HW, 3)
        return np.stack([cam @ self.axes(ego_yaw + VIEW_YAW[v]) for v in VIEWS])

    def project(self, points: np.ndarray, ego_yaw: float, origin: np.ndarray) -> np.ndarray:
        """World points (..., 3) → (V, ..., 3) camera coordinates (x right, y down, z forward)."""
        rel = np.asarray(points) - origin
        return np.stack([rel @ self.axes(ego_yaw + VIEW_YAW[v]).T for v in VIEWS])


def aces_filmic(x: np.ndarray) -> np.ndarray:
    """Narkowicz's fit of the ACES filmic tone curve (Unreal Engine's, hence CARLA's look).

    Its toe is linear with slope ≈ 0.21: dark values are crushed, not lifted as a pure
    gamma would, which is why night images come out nearly black.
    """
    return np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)


def srgb_encode(v: np.ndarray) -> np.ndarray:
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)


@dataclass(frozen=True)
class CameraModel:
    """RGB sensor: auto-exposure with a capped gain, shot + read noise, tone curve, 8 bits.

    Scene radiance is in units where a white (albedo 1) surface facing the noon sun is
    ≈ 1.2. Auto-exposure scales the mean luminance of all four views to `key`, the gain
    clipped to [min_gain, max_gain]; at night the cap is what leaves the image dark.
    """

    key: float = 0.22
    min_gain: float = MIN_GAIN
    max_gain: float = DEFAULT_GAIN_CAP
    full_well_e: float = 4000.0  # electrons at exposed value 1.0
    read_noise_e: float = DEFAULT_READ_NOISE_E

    def gain(self, linear: np.ndarray) -> float:
        """Exposure gain for (…, 3) linear radiance (Rec.601 luminance, as the DVS uses)."""
        lum = linear[..., 0] * 0.2989 + linear[..., 1] * 0.587 + linear[..., 2] * 0.114
        mean = float(np.mean(lum))
        return float(np.clip(self.key / max(mean, 1e-9), self.min_gain, self.max_gain))

    def capture(self, linear: np.ndarray, gain: float, rng: np.random.Generator) -> np.ndarray:
        """(…, 3) linear radiance → (…, 3) uint8 sRGB-encoded image."""
        electrons = np.clip(linear * gain, 0.0, 4.0) * self.full_well_e
        # Gaussian approximation of Poisson shot noise, plus read noise; both in electrons.
        noise = rng.standard_normal(electrons.shape, dtype=np.float32)
        noisy = electrons + noise * np.sqrt(electrons + self.read_noise_e ** 2)
        exposed = np.maximum(noisy, 0.0) / self.full_well_e
        out = srgb_encode(aces_filmic(exposed))
        return np.floor(out * 255.0 + 0.5).astype(np.uint8)
