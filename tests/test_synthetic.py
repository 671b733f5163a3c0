"""The scene generator: determinism, geometry, multi-view consistency, DVS and night."""


import numpy as np
import pytest

from rgbdvs.constants import CLASSES, VIEWS
from rgbdvs.synthetic import (Box, CameraRig, Scene, UniformGround, generate_sample, generate_split,
                              render_frame, render_sample, sample_scene, split_spec)
from rgbdvs.synthetic.scene import CLASS_ID, TEXTURE_VEHICLE

S = 48  # small images keep the suite fast


def _same(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in
               ("rgb", "dvs", "seg_palette", "mask", "depth_gray", "depth_m")) and \
        all(np.array_equal(x, y) for x, y in zip(a.events, b.events)) and a.meta == b.meta


def test_same_seed_same_sample_and_index_alone():
    run = list(generate_split("A", "val", range(3), seed=3, image_size=S, workers=0, progress=False))
    alone = generate_sample("A", "val", 2, seed=3, image_size=S)
    assert _same(run[2], alone)
    assert _same(generate_sample("A", "val", 2, seed=3, image_size=S), alone)
    other = generate_sample("A", "val", 2, seed=4, image_size=S)
    assert not np.array_equal(other.rgb, alone.rgb)
    assert not np.array_equal(run[1].rgb, run[2].rgb)


def test_sample_shapes_and_meta():
    s = generate_sample("B", "test", 0, image_size=S)
    V = len(VIEWS)
    assert s.rgb.shape == (V, S, S, 3) and s.rgb.dtype == np.uint8
    assert s.dvs.shape == (V, 2, S, S) and set(np.unique(s.dvs)) <= {0, 255}
    assert s.mask.shape == (V, len(CLASSES), S, S) and s.mask.max() <= 1
    assert s.mask.sum(1).max() <= 1  # one class per pixel
    assert s.depth_gray.shape == (V, S, S) and s.depth_m.dtype == np.float32
    assert len(s.events) == V
    assert s.meta["town"] == "town01" and s.meta["region"] == "east" and s.meta["set"] == "B"
    t = s.to_tensors()
    assert t["rgb"].shape == (V, 3, S, S) and t["seg"].shape == (V, 6, S, S)
    assert t["depth"].shape == (V, 1, S, S) and float(t["dvs"].max()) <= 1.0


def test_split_specs_separate_towns_and_regions():
    assert split_spec("A", "train").town == "town01"
    assert {split_spec("A", s).region for s in ("val", "test")} == {"west", "east"}
    assert split_spec("A", "val").town == split_spec("A", "test").town == "town02"
    assert split_spec("B", "train").town == "town02" and split_spec("B", "test").town == "town01"
    for split, side in (("val", 1), ("test", -1)):  # ego stays in its half of town02
        for i in range(5):
            scene, _ = sample_scene("A", split, i)
            assert side * (300.0 - scene.ego_xy[0]) > 0
    with pytest.raises(ValueError, match="unknown set"):
        split_spec("C", "train")


def test_flat_ground_depth_matches_hand_computation():
    rig = CameraRig(image_size=S)
    f = render_frame(Scene(), 0.0, rig)
    th = np.radians(rig.pitch_deg)
    for row in (S // 2, S // 2 + 5, S - 1):
        y = (row + 0.5 - S / 2) / rig.focal_px  # normalised image coordinate, down
        alpha = np.arctan(y)  # the ray's angle below the optical axis
        euclid_in_plane = rig.height_m / np.sin(th + alpha)  # range of the ray in the camera's vertical plane
        planar = euclid_in_plane * np.cos(alpha)  # CARLA depth: along the optical axis
        np.testing.assert_allclose(f.depth_m[:, row, S // 2], planar, rtol=1e-4)
    assert (f.depth_m[:, 0] == 1000.0).all()  # the top row sees the sky (25° above horizon)
    assert (f.cls[:, 0] == CLASS_ID["sky"]).all() and (f.cls[:, -1] == CLASS_ID["road"]).all()


def test_wall_ahead_gives_its_planar_depth():
    rig = CameraRig(image_size=S)
    D = 3.0  # the optical axis drops 3·tan 20° ≈ 1.1 m by then: it meets the wall, not the ground
    f = render_frame(Scene(boxes=[Box(center=(D + 0.5, 0.0), size=(1.0, 20.0, 10.0), cls="vehicle")]), 0.0, rig)
    th = np.radians(rig.pitch_deg)
    c = S // 2
    for row, col in ((c - 1, c - 1), (c, c)):
        x, y = ((np.array([col, row]) + 0.5 - S / 2) / rig.focal_px)
        dx = np.cos(th) - y * np.sin(th)  # world x component of the ray (forward component 1)
        np.testing.assert_allclose(f.depth_m[0, row, col], D / dx, rtol=1e-5)
    assert f.cls[0, c, c] == CLASS_ID["vehicle"]


def test_four_views_show_one_scene():
    car = Box(center=(0.0, 4.0), size=(4.5, 1.8, 1.5), cls="vehicle")  # beside the ego, on its left
    s = render_sample(Scene(boxes=[car]), {}, image_size=S)
    veh = s.mask[:, CLASSES.index("vehicle")]
    assert veh[VIEWS.index("left")].sum() > 50
    assert veh[VIEWS.index("front")].sum() == 0 and veh[VIEWS.index("back")].sum() == 0
    assert veh[VIEWS.index("right")].sum() == 0
    # Turned to face the car (yaw +90°), the front camera sees what the left one saw.
    turned = render_sample(Scene(boxes=[car], ego_yaw=np.pi / 2), {}, image_size=S)
    np.testing.assert_array_equal(turned.mask[0], s.mask[VIEWS.index("left")])


def _street(time_of_day="noon", ego_speed=8.0, car_speed=6.0):
    ground = UniformGround("road", (0.12, 0.12, 0.12))
    boxes = [Box(center=(15.0, 6.0), size=(30.0, 2.0, 8.0), cls="building", albedo=(0.5, 0.3, 0.2)),
             Box(center=(15.0, -6.5), size=(30.0, 2.0, 8.0), cls="building", albedo=(0.3, 0.3, 0.35)),
             Box(center=(9.0, -2.0), size=(4.5, 1.8, 0.9), z0=0.25, cls="vehicle", albedo=(0.6, 0.05, 0.05),
                 velocity=(car_speed, 0.0), texture=TEXTURE_VEHICLE),
             Box(center=(7.0, 3.5), size=(0.3, 0.5, 1.7), cls="pedestrian", albedo=(0.1, 0.1, 0.3),
                 velocity=(0.0, -1.2)),
             Box(center=(12.0, 4.5), size=(0.2, 0.2, 6.0), cls="pole", albedo=(0.3, 0.3, 0.3))]
    return Scene(boxes=boxes, ground=ground, ego_speed=ego_speed, time_of_day=time_of_day,
                 ego_headlights=False)


def test_static_scene_gives_no_events_and_motion_does():
    still = _street(ego_speed=0.0, car_speed=0.0)
    still.boxes.velocity[:] = 0  # the pedestrian stops too
    s = render_sample(still, {}, image_size=S)
    assert sum(len(e) for e in s.events) == 0 and s.dvs.max() == 0
    only_walker = render_sample(_street(ego_speed=0.0, car_speed=0.0), {}, image_size=S)
    walker = only_walker.dvs.max((0, 1)) > 0
    assert 0 < walker.sum() < 0.01 * walker.size  # a few pixels at the pedestrian only
    moving = render_sample(_street(), {}, image_size=S)
    assert sum(len(e) for e in moving.events) > 100 and moving.dvs.max() == 255


def test_night_kills_rgb_contrast_but_not_dvs():
    def lum(rgb):
        return rgb[..., 0] * 0.2989 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114

    day = render_sample(_street("noon"), {}, image_size=64, noise_seed=1)
    night = render_sample(_street("night"), {}, image_size=64, noise_seed=1)
    ratio = lum(day.rgb.astype(float)).std() / lum(night.rgb.astype(float)).std()
    assert ratio > 5, ratio
    a, b = day.dvs.max(1) > 0, night.dvs.max(1) > 0
    iou = (a & b).sum() / (a | b).sum()
    assert iou > 0.5, iou


def test_bad_names_raise():
    with pytest.raises(ValueError, match="weather"):
        Scene(weather="snowy")
    with pytest.raises(ValueError, match="cls"):
        Scene(boxes=[Box(center=(0, 0), size=(1, 1, 1), cls="tree")])


def test_conditions_grid_renders_one_scene_under_all_sixteen_conditions():
    from rgbdvs.analysis.figures import conditions_grid

    fig = conditions_grid(image_size=32)
    images = [ax.images[0].get_array() for ax in fig.axes]
    assert len(images) == 4 * 4 * 2  # times × weathers × (RGB, DVS)
    rgb_noon, rgb_night = np.asarray(images[8], float), np.asarray(images[24], float)  # sunny, rows noon / night
    assert rgb_night.mean() < rgb_noon.mean()


# ---- the shading helpers of render._shade, on hand-built hits ---------------------------
from rgbdvs.synthetic import render  # noqa: E402
from rgbdvs.synthetic.lighting import make_lighting  # noqa: E402
from rgbdvs.synthetic.scene import TEXTURE_WINDOWS, BoxArray  # noqa: E402


def test_first_surface_adds_the_ground_where_nothing_is_nearer():
    origin = np.array([0.0, 0.0, 2.0])
    d = np.array([[1, 0, -0.5], [1, 0, -0.5], [1, 0, -0.5], [1, 0, 0.5], [1, 0, -0.001]])
    t_box = np.array([np.inf, 3.0, 5.0, np.inf, np.inf])  # box hits: none, nearer, farther
    t, box_id, sky, is_box, is_ground = render._first_surface(origin, d, t_box, np.array([-1, 7, 7, -1, -1]))
    # The ground is 2 m down at 0.5 m per unit of t: t = 4; the last ray meets it at 2000 m.
    np.testing.assert_array_equal(t, [4.0, 3.0, 4.0, np.inf, 2000.0])
    np.testing.assert_array_equal(box_id, [-1, 7, -1, -1, -1])
    np.testing.assert_array_equal(sky, [False, False, False, True, True])  # beyond SKY_DEPTH_M
    np.testing.assert_array_equal(is_box, [False, True, False, False, False])
    np.testing.assert_array_equal(is_ground, [True, False, True, False, False])


def _one_box(center_xyz, half, yaw=0.0, texture=0, cls="vehicle"):
    return BoxArray(center=np.array([center_xyz], float), half=np.array([half], float), yaw=np.array([yaw]),
                    cls=np.array([CLASS_ID[cls]], np.int16), albedo=np.full((1, 3), 0.5, np.float32),
                    velocity=np.zeros((1, 2)), texture=np.array([texture], np.int8),
                    emission=np.zeros((1, 3), np.float32))


def test_box_hits_frame_normal_and_height():
    boxes = _one_box((10.0, 0.0, 1.0), (2.0, 1.0, 1.0), yaw=np.pi / 2)  # turned to face +y
    hits = render._BoxHits.at(boxes, np.array([0]), np.array([1], np.int8), np.array([[10.0, 2.0, 1.5]]))
    np.testing.assert_allclose(hits.local, [[2.0, 0.0, 0.5]], atol=1e-12)  # on its +x (front) face
    assert hits.axis[0] == 0 and hits.positive[0] and hits.height[0] == 1.5
    np.testing.assert_allclose(hits.normal(boxes), [[0.0, 1.0, 0.0]], atol=1e-12)


def test_windows_sit_on_the_wall_grid_and_some_are_lit():
    wall = _one_box((0.0, 0.0, 5.0), (10.0, 10.0, 5.0), texture=TEXTURE_WINDOWS, cls="building")
    # Points in the box frame (yaw 0: world = local + centre). On the +x wall u = local y + 10 m
    # along it, and the height above the bottom is local z + 5 m.
    local = np.array([[10.0, -8.0, -3.0],  # u = 2, height 2: inside the cell (1.2..2.8, 1.2..2.6)
                      [10.0, -9.5, -3.0],  # u = 0.5: between windows
                      [10.0, -8.0, -4.5],  # height 0.5: below the first row
                      [3.0, -8.0, 5.0]])  # on the roof
    face = np.array([1, 1, 1, 5], np.int8)
    hits = render._BoxHits.at(wall, np.zeros(4, np.int64), face, local + wall.center)
    win, lit = render._windows(hits, wall, texture_seed=0)
    np.testing.assert_array_equal(win, [True, False, False, False])
    # A whole wall of window centres: about a fifth lit, and only windows.
    u, z = np.meshgrid(np.arange(5) * 4.0 + 2.0, np.arange(2) * 3.5 + 2.0)
    grid = np.stack([np.full(u.size, 10.0), u.ravel() - 10.0, z.ravel() - 5.0], 1)
    hits = render._BoxHits.at(wall, np.zeros(len(grid), np.int64), np.ones(len(grid), np.int8),
                              grid + wall.center)
    win, lit = render._windows(hits, wall, texture_seed=0)
    assert win.all() and not np.any(lit & ~win)
    many = [render._windows(hits, wall, texture_seed=s)[1].mean() for s in range(40)]
    assert 0.1 < np.mean(many) < 0.3


def test_vehicle_lamps_on_front_and_back_faces():
    car = _one_box((0.0, 0.0, 0.65), (2.2, 0.9, 0.4), texture=TEXTURE_VEHICLE)  # bottom at 0.25 m
    # Height 0.4 m above the bottom, 0.6 m off the centre line: a lamp; the centre line is not.
    local = np.array([[2.2, 0.6, 0.0], [-2.2, -0.6, 0.0], [2.2, 0.0, 0.0], [0.0, 0.9, 0.0]])
    face = np.array([1, 0, 1, 3], np.int8)  # front, back, front, side
    hits = render._BoxHits.at(car, np.zeros(4, np.int64), face, local + car.center)  # yaw 0: a shift
    head, tail = render._vehicle_lamps(hits, car)
    np.testing.assert_array_equal(head, [True, False, False, False])
    np.testing.assert_array_equal(tail, [False, True, False, False])


def test_point_light_hand_worked():
    light = make_lighting("sunny", "night")
    up = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    points = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    lamp = np.array([0.0, 0.0, 3.0])
    got = render._point_light(points, up, lamp, 2.0, None, light)
    # Below the lamp: I / (d² + 1) = 2 / 10. At 45°: cos 45° · 2 / 19, times cos² 45° from the nadir.
    np.testing.assert_allclose(got, [2.0 / 10.0, np.sqrt(0.5) * 2.0 / 19.0 * 0.5], rtol=1e-8)
    # A headlight pointing down lights the point on its axis fully, the one 45° off not at all.
    spot = render._point_light(points, up, lamp, 40.0, np.array([0.0, 0.0, -1.0]), light)
    np.testing.assert_allclose(spot, [40.0 / 10.0, 0.0], rtol=1e-8)


def test_irradiance_walls_see_sixty_percent_of_the_sky():
    light = make_lighting("cloudy", "noon")
    away = -np.array([light.sun_dir[0], light.sun_dir[1], 0.0])  # a wall facing away from the sun
    normals = np.array([away / np.linalg.norm(away), [0.0, 0.0, 1.0]])
    irr = render._irradiance(normals, np.zeros((2, 3)), light, None)
    np.testing.assert_allclose(irr[0], 0.6 * light.sky_rgb)
    np.testing.assert_allclose(irr[1], max(light.sun_dir[2], 0.0) * light.sun_rgb + light.sky_rgb)


# ---- the scene-sampling helpers of generate.sample_scene -------------------------------
from rgbdvs.synthetic import generate  # noqa: E402
from rgbdvs.synthetic.towns import get_town  # noqa: E402


def test_road_users_keep_their_gaps():
    users = generate._RoadUsers(ego_xy=np.array([0.0, 0.0]))
    assert not users.free(np.array([8.0, 0.0]), 7.0)  # vehicles stay 10 m from the ego, not 7
    assert users.free(np.array([10.5, 0.0]), 7.0)
    assert users.free(np.array([3.0, 0.0]), 2.5)  # pedestrians only their own gap
    users.add([("row",)] * 2, np.array([20.0, 0.0]), yaw=np.pi / 2, speed=3.0)
    assert not users.free(np.array([26.0, 0.0]), 7.0) and users.free(np.array([27.5, 0.0]), 7.0)
    np.testing.assert_allclose(users.velocities, [(0.0, 3.0)] * 2, atol=1e-12)  # one per row


def test_ego_drives_on_the_right_lane_and_traffic_keeps_clear():
    town = get_town("town01")
    x_range = generate._region_x(town, "all")
    for i in range(8):
        rng = np.random.default_rng(i)
        ego = generate._sample_ego(rng, town, x_range)
        right = np.array([np.sin(ego.yaw), -np.cos(ego.yaw)])
        np.testing.assert_allclose(ego.xy - ego.centre, right * town.half_road / 2, atol=1e-9)
        assert ego.speed == 0.0 or 3.0 <= ego.speed <= 13.0
        users = generate._RoadUsers(ego_xy=ego.xy)
        generate._add_vehicles(rng, town, x_range, ego, users)
        centres = np.array(users.centres)
        assert len(centres) >= 1
        assert np.hypot(*(centres - ego.xy).T).min() > 10.0
        gaps = np.hypot(*(centres[:, None] - centres[None]).transpose(2, 0, 1))
        assert (gaps[~np.eye(len(centres), dtype=bool)] > 7.0).all()


def test_static_near_drops_far_small_things_only():
    town = get_town("town02")
    xy = np.array([150.0, 150.0])
    static = generate._static_near(town, xy)
    dist = np.hypot(static.center[:, 0] - xy[0], static.center[:, 1] - xy[1])
    small = static.cls != CLASS_ID["building"]
    assert small.any() and (dist[small] <= generate.SMALL_RADIUS_M).all()
    assert (dist[~small] > generate.SMALL_RADIUS_M).any()  # buildings stay out to STATIC_RADIUS_M
    near = town.near(xy, generate.STATIC_RADIUS_M)
    assert (near.cls == CLASS_ID["building"]).sum() == (~small).sum()  # no building dropped


def test_sample_seed_streams_differ_and_name_the_sample():
    scene_seed = generate.sample_seed("B", "val", 7, 3)
    assert scene_seed.entropy == [3, 1, 1, 7]
    noise = generate.sample_seed("B", "val", 7, 3, 1)
    assert noise.entropy == [3, 1, 1, 7, 1]
    assert not np.array_equal(scene_seed.generate_state(4), noise.generate_state(4))
