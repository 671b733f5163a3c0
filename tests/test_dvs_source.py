"""The generator's dvs_source: CARLA's events from 8-bit frames vs events from linear light."""

import json

import numpy as np
import pytest
from test_synthetic import _street

from rgbdvs.data import write_dataset
from rgbdvs.synthetic import generate_sample, render_sample
from rgbdvs.synthetic.carla_dvs import carla_events
from rgbdvs.synthetic.generate import DT_NS

S = 48


@pytest.fixture(scope="module")
def pair():
    """The hand-built street (moving ego, car, walker, pole) at night, rendered with both sources."""
    return {src: render_sample(_street("night"), {"index": 0}, image_size=S, noise_seed=3, dvs_source=src)
            for src in ("carla", "linear")}


def test_sources_share_the_image_and_differ_in_events(pair):
    carla, linear = pair["carla"], pair["linear"]
    for name in ("rgb", "mask", "depth_gray", "depth_m"):
        np.testing.assert_array_equal(getattr(carla, name), getattr(linear, name))
    assert not np.array_equal(carla.dvs, linear.dvs)
    assert sum(len(e) for e in carla.events) != sum(len(e) for e in linear.events)


def test_carla_events_are_carla_formula_on_the_two_8bit_frames(pair):
    sample = pair["carla"]
    frames = sample.frames_8bit()
    assert frames.dtype == np.uint8 and frames.shape == (2, 4, S, S, 3)
    np.testing.assert_array_equal(frames[1], sample.rgb)  # frame 2's capture is the RGB image
    assert not np.array_equal(frames[0], frames[1])  # the scene moved between them
    for v, events in enumerate(sample.events):
        np.testing.assert_array_equal(events, carla_events(frames[0, v], frames[1, v], 0, DT_NS))
    assert sum(len(e) for e in sample.events) > 0


def test_static_scene_fires_no_carla_events():
    """Both frames share one noise draw, as CARLA renders without temporal noise."""
    still = _street("night", ego_speed=0.0, car_speed=0.0)
    still.boxes.velocity[:] = 0
    sample = render_sample(still, {}, image_size=S, dvs_source="carla")
    assert sum(len(e) for e in sample.events) == 0 and sample.dvs.max() == 0


def test_metadata_records_the_source(pair, tmp_path):
    assert pair["carla"].meta["dvs_source"] == "carla" and pair["linear"].meta["dvs_source"] == "linear"
    assert pair["linear"].rgb_frame1 is None
    with pytest.raises(ValueError, match="frame 1 was not captured"):
        pair["linear"].frames_8bit()
    sizes = {"train": 0, "val": 0, "test": 1}
    write_dataset(tmp_path / "carla", "A", sizes=sizes, image_size=16, workers=0, progress=False,
                  splits=("test",), dvs_source="carla")
    write_dataset(tmp_path / "linear", "A", sizes=sizes, image_size=16, workers=0, progress=False,
                  splits=("test",))
    carla_csv = (tmp_path / "carla" / "Te2" / "metadata.csv").read_text().splitlines()
    linear_csv = (tmp_path / "linear" / "Te2" / "metadata.csv").read_text().splitlines()
    assert carla_csv[0].endswith(",dvs_source") and carla_csv[1].endswith(",carla")
    # "linear" writes no dvs_source field (absent = linear).
    assert "dvs_source" not in linear_csv[0]
    assert "dvs_source" not in json.loads(next((tmp_path / "linear" / "TeSet" / "meta").glob("*.json")).read_text())
    with pytest.raises(ValueError, match="dvs_source"):  # a root of the other source is not reused
        write_dataset(tmp_path / "linear", "A", sizes=sizes, image_size=16, workers=0, progress=False,
                      splits=("test",), dvs_source="carla")


def test_generate_sample_takes_the_source_and_rejects_unknown_ones():
    carla = generate_sample("B", "test", 1, image_size=16, dvs_source="carla")
    linear = generate_sample("B", "test", 1, image_size=16)
    np.testing.assert_array_equal(carla.rgb, linear.rgb)
    assert carla.meta["dvs_source"] == "carla" and linear.meta["dvs_source"] == "linear"
    with pytest.raises(KeyError, match="valid: carla, linear"):
        generate_sample("B", "test", 1, image_size=16, dvs_source="esim")
