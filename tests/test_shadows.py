"""Lamp occlusion: segments from a light to surface points blocked by boxes, and the shadows."""

import numpy as np
import pytest

from rgbdvs.synthetic.degradation import Degradation
from rgbdvs.synthetic import Box, BoxArray, Scene, UniformGround, render_sample
from rgbdvs.synthetic.scene import rotate_z
from rgbdvs.synthetic.shadows import segments_blocked

CUBE = BoxArray.from_boxes([Box(center=(5.0, 0.0), size=(2.0, 2.0, 2.0))])  # x, y ∈ [4, 6], z ∈ [0, 2]
LAMP = np.array([0.0, 0.0, 3.0])


@pytest.mark.parametrize("point, blocked", [((10.0, 0.0, 0.0), True),  # straight behind the cube
                                            ((10.0, 10.0, 0.0), False),  # off to the side
                                            ((2.0, 0.0, 0.0), False),  # between lamp and cube
                                            ((5.0, 0.0, 2.01), False),  # on its roof, facing the lamp
                                            ((6.5, 0.0, 0.0), True)])  # in its shadow, near its foot
def test_known_segments(point, blocked):
    assert segments_blocked(np.array([point]), LAMP, CUBE).tolist() == [blocked]


def test_azimuth_wrap_at_minus_x_and_light_above_the_footprint():
    behind = BoxArray.from_boxes([Box(center=(-5.0, 0.0), size=(2.0, 2.0, 2.0))])  # azimuth ±pi from the lamp
    points = np.array([[-10.0, 0.01, 0.0], [-10.0, -0.01, 0.0], [-10.0, 5.0, 0.0]])
    assert segments_blocked(points, LAMP, behind).tolist() == [True, True, False]
    under = BoxArray.from_boxes([Box(center=(0.0, 0.0), size=(2.0, 2.0, 2.0))])  # the lamp right above it
    points = np.array([[1.2, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, -1.2, 0.0], [-4.0, 0.1, 0.0]])
    assert segments_blocked(points, LAMP, under).tolist() == [True, False, True, False]


def _brute_force(points, light, boxes):
    """Every (point, box) pair through the slab test: what the azimuth culling must agree with."""
    out = np.zeros(len(points), bool)
    for b in range(len(boxes)):
        o = rotate_z(light - boxes.center[b], -boxes.yaw[b])
        d = rotate_z(points - light, -boxes.yaw[b])
        d = np.where(np.abs(d) < 1e-12, 1e-12, d)
        t1, t2 = (-boxes.half[b] - o) / d, (boxes.half[b] - o) / d
        tn, tf = np.minimum(t1, t2).max(1), np.maximum(t1, t2).min(1)
        out |= (tn < tf) & (tf > 0) & (tn < 1)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_brute_force_on_random_boxes(seed):
    rng = np.random.default_rng(seed)
    n = 25
    boxes = BoxArray.from_boxes([Box(center=tuple(rng.uniform(-20, 20, 2)),
                                     size=(*rng.uniform(0.3, 6, 2), rng.uniform(0.3, 3)),
                                     yaw=float(rng.uniform(-np.pi, np.pi)), z0=float(rng.uniform(0, 1)))
                                 for _ in range(n)])  # all below the light
    points = np.column_stack([rng.uniform(-30, 30, (3000, 2)), rng.uniform(0, 4, 3000)])
    light = np.array([*rng.uniform(-5, 5, 2), rng.uniform(4.5, 9)])
    got = segments_blocked(points, light, boxes)
    np.testing.assert_array_equal(got, _brute_force(points, light, boxes))
    assert 0 < got.sum() < len(got)


def test_empty_inputs():
    assert segments_blocked(np.zeros((0, 3)), LAMP, CUBE).shape == (0,)
    assert not segments_blocked(np.ones((3, 3)), LAMP, BoxArray.empty()).any()


def _lamp_and_walker():
    """Night, one low street lamp at (8, 4) and a 2 m box beside it in front of the ego car: the box
    shadows the road on its far side (−y), which the front camera sees."""
    box = Box(center=(8.0, 0.5), size=(1.0, 1.0, 2.0), cls="pedestrian", albedo=(0.4, 0.4, 0.4))
    return Scene(boxes=[box], ground=UniformGround("road", (0.3, 0.3, 0.3)), time_of_day="night",
                 lamps=np.array([[8.0, 4.0, 3.5]]), ego_headlights=False)


def test_occlusion_only_darkens_and_casts_a_shadow_on_the_road():
    kwargs = dict(image_size=32, noise_seed=1, keep_linear=True)
    lit = render_sample(_lamp_and_walker(), {}, **kwargs)
    shaded = render_sample(_lamp_and_walker(), {}, degradation=Degradation(lamp_occlusion=True), **kwargs)
    assert shaded.meta["lamp_occlusion"] is True and "lamp_occlusion" not in lit.meta
    a, b = lit.linear[1].sum(-1), shaded.linear[1].sum(-1)  # frame 2, (V, H, W)
    assert (b <= a * (1 + 1e-6)).all()  # shadows take light away, never add it
    road = shaded.mask[:, 1].astype(bool)
    shadow = road & (b < 0.8 * a)
    assert shadow[0].sum() >= 5 and shadow[1:].sum() == 0  # in the front view only: the lamp is ahead
    assert (a == b)[road].mean() > 0.5  # the road the lamp sees is lit exactly as without occlusion
    assert shaded.rgb[0][shadow[0]].mean() < lit.rgb[0][shadow[0]].mean()


def test_occlusion_of_a_generated_night_sample_darkens_it():
    from rgbdvs.synthetic import generate_sample

    lit = generate_sample("A", "test", 1, image_size=24)
    shaded = generate_sample("A", "test", 1, image_size=24, degradation=Degradation(lamp_occlusion=True))
    assert lit.meta["time_of_day"] == "night"
    assert shaded.rgb.astype(float).mean() < lit.rgb.astype(float).mean()
    np.testing.assert_array_equal(shaded.mask, lit.mask)
