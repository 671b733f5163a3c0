"""Illumination and atmosphere for a weather and a time of day.

Units: irradiance such that a white surface facing the noon sun in clear weather reflects
radiance ≈ 1.2. Time of day scales all natural light (noon 1, morning 0.45, evening 0.35,
night 0.006) and tints it; weather splits it between direct sun and diffuse sky (overcast,
rain and fog flatten the light) and sets the visibility of the exp(−distance/visibility)
haze. At night street lamps and headlights are the only strong light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TIME_SCALE = {"morning": 0.45, "noon": 1.0, "evening": 0.35, "night": 0.006}
TIME_TINT = {"morning": (1.0, 0.86, 0.70), "noon": (1.0, 1.0, 1.0),
             "evening": (1.0, 0.72, 0.50), "night": (0.60, 0.72, 1.0)}
SUN_ELEVATION_DEG = {"morning": 15.0, "noon": 62.0, "evening": 10.0, "night": -30.0}
SUN_AZIMUTH = {"morning": 0.0, "noon": -np.pi / 2, "evening": np.pi, "night": 0.0}
# (direct sun, diffuse sky, visibility m, rain streaks)
WEATHER_LIGHT = {"sunny": (1.0, 0.30, 4000.0, False), "cloudy": (0.12, 0.55, 1500.0, False),
                 "rainy": (0.05, 0.40, 250.0, True), "foggy": (0.08, 0.50, 50.0, False)}
SKY_COLOUR = {"sunny": (0.30, 0.50, 0.95), "cloudy": (0.62, 0.64, 0.68),
              "rainy": (0.45, 0.47, 0.50), "foggy": (0.60, 0.60, 0.60)}


@dataclass(frozen=True)
class Lighting:
    sun_dir: np.ndarray  # (3,) unit vector toward the sun
    sun_rgb: np.ndarray  # (3,) direct irradiance (0 when the sun is down)
    sky_rgb: np.ndarray  # (3,) diffuse irradiance from the sky hemisphere
    sky_radiance: np.ndarray  # (3,) colour of the sky background
    fog_rgb: np.ndarray  # (3,) radiance distant things fade to
    visibility_m: float
    rain: bool
    lights_on: bool  # street lamps, head- and tail-lights, lit windows

    # Local lights, in the same irradiance units (at 1 m).
    lamp_intensity: float = 2.0
    lamp_rgb: tuple[float, float, float] = (1.0, 0.82, 0.55)
    headlight_intensity: float = 40.0
    headlight_cos_outer: float = 0.85  # ≈ 32° half-angle cone


def make_lighting(weather: str, time_of_day: str, *, sun_azimuth: float | None = None,
                  visibility_m: float | None = None) -> Lighting:
    if weather not in WEATHER_LIGHT:
        raise ValueError(f"make_lighting: unknown weather {weather!r}, expected one of {tuple(WEATHER_LIGHT)}")
    if time_of_day not in TIME_SCALE:
        raise ValueError(f"make_lighting: unknown time of day {time_of_day!r}, expected one of {tuple(TIME_SCALE)}")
    sun_k, sky_k, vis, rain = WEATHER_LIGHT[weather]
    scale = TIME_SCALE[time_of_day]
    tint = np.array(TIME_TINT[time_of_day])
    el = np.radians(SUN_ELEVATION_DEG[time_of_day])
    az = SUN_AZIMUTH[time_of_day] if sun_azimuth is None else sun_azimuth
    sun_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    night = time_of_day == "night"
    sun_rgb = np.zeros(3) if night else sun_k * scale * tint
    sky_rgb = (sky_k + (0.25 if night else 0.0)) * scale * tint  # moon and sky glow at night
    sky_radiance = np.array(SKY_COLOUR[weather]) * scale * tint * (1.3 if not night else 0.6)
    fog = sky_rgb * 1.1 + (0.004 if night else 0.0)  # lamps glow in night haze
    return Lighting(sun_dir=sun_dir, sun_rgb=sun_rgb, sky_rgb=sky_rgb, sky_radiance=sky_radiance,
                    fog_rgb=fog, visibility_m=vis if visibility_m is None else visibility_m,
                    rain=rain, lights_on=night)
