"""The darkness / RGB-noise / DVS-model sweep test set: one set of trained A0/A1
models evaluated across levels of how much the RGB camera loses.

The sweep's scenes are the set's test scenes (its test town and region) drawn from their own
seed stream (``SWEEP_STREAM`` appended to each sample's seed words), so none coincides with a
training, validation or test sample of the ordinary data. Each sample draws one level per axis
of ``SWEEP_LEVELS``, independently and uniformly, from its own seed; the levels, the scene
stream and the sample's RGB signal measures (rgbdvs.synthetic.rgb_signal) go into its metadata, hence
into metadata.csv and every per-sample evaluation table.

Axes (the levels are our choice):

* ``night_light`` 1, 1/3, 1/10 of the default night light (rgbdvs.synthetic.degradation: all light at night);
* ``read_noise`` 6, 12, 24 electrons (1x, 2x, 4x the default);
* ``dvs_model`` "carla" (CARLA's defaults), "carla_sigma" (threshold noise sigma_pos =
  sigma_neg = 0.03, a tenth of C), "linear" (events from linear light);
* ``lamp_occlusion`` off / on (lamps and headlights cast the boxes' shadows);
* ``force_night`` off (the scene's own time of day: a quarter are nights) / on (the scene is
  made a night scene), so that about 5/8 of the set is at night, where ``night_light`` acts.

Left out: the gain cap (at night the capped gain and the light level multiply, so a lower cap
is a lower night light) and the refractory period (with two frames per sample it cannot
change the rasterised DVS image, rgbdvs.synthetic.degradation).

The set is written in the authors' layout as the set's TEST split of its own root, read by
``rgbdvs.data.AuthorsLayoutDataset(root, (set_name, "test"))``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from rgbdvs.data import SPLIT_DIR, file_id, write_sample, write_split_index
from rgbdvs.synthetic.degradation import Degradation
from rgbdvs.synthetic.rgb_signal import rgb_signal
from rgbdvs.splits import check_set, split_spec

__all__ = ["DVS_MODELS", "SWEEP_LEVELS", "SWEEP_SIZE", "SWEEP_STREAM", "sweep_degradation", "sweep_levels",
           "sweep_sample", "write_sweep_set"]

SWEEP_STREAM = 10  # a stream number the ordinary data's seed words never end in
SWEEP_SIZE = 1000
LEVEL_KEY = 2  # sample_seed(..., SWEEP_STREAM, LEVEL_KEY): the levels' draw (1 is the camera noise)
DVS_MODELS = {"carla": {"dvs_source": "carla"},
              "carla_sigma": {"dvs_source": "carla", "sigma_cp": 0.03, "sigma_cm": 0.03},
              "linear": {"dvs_source": "linear"}}
SWEEP_LEVELS = {"night_light": (1.0, 1 / 3, 1 / 10), "read_noise": (6.0, 12.0, 24.0),
                "dvs_model": tuple(DVS_MODELS), "lamp_occlusion": (False, True), "force_night": (False, True)}


def _sample_seed(set_name: str, index: int, seed: int, *stream: int) -> np.random.SeedSequence:
    from rgbdvs.synthetic.generate import sample_seed

    return sample_seed(set_name, "test", index, seed, SWEEP_STREAM, *stream)


def sweep_levels(set_name: str, index: int, *, seed: int = 0) -> dict:
    """The levels of sweep sample ``index``: one per axis of SWEEP_LEVELS, drawn in axis order."""
    rng = np.random.default_rng(_sample_seed(set_name, index, seed, LEVEL_KEY))
    return {axis: levels[int(rng.integers(len(levels)))] for axis, levels in SWEEP_LEVELS.items()}


def sweep_degradation(levels: dict) -> Degradation:
    """The generator settings of one sample's levels (``force_night`` is a scene change, not one)."""
    return Degradation(night_light=levels["night_light"], read_noise=levels["read_noise"],
                       lamp_occlusion=levels["lamp_occlusion"], **DVS_MODELS[levels["dvs_model"]])


def sweep_sample(set_name: str, index: int, *, seed: int = 0, image_size: int = 128):
    """Sweep sample ``index`` of a set: its scene, levels, render and metadata."""
    from rgbdvs.synthetic.generate import render_sample, sample_scene

    levels = sweep_levels(set_name, index, seed=seed)
    degradation = sweep_degradation(levels)
    scene, meta = sample_scene(set_name, "test", index, seed=seed, stream=(SWEEP_STREAM,))
    if levels["force_night"]:  # nothing else the scene drew depends on its time of day at night
        scene.time_of_day = meta["time_of_day"] = "night"
    sample = render_sample(scene, meta, image_size=image_size, noise_seed=_sample_seed(set_name, index, seed, 1),
                           degradation=degradation)
    # Every level explicitly (defaults too), so that evaluation tables can group by each.
    explicit = {k: v for k, v in dataclasses.asdict(degradation).items() if k != "dvs_source"}
    signal = rgb_signal(sample.rgb, sample.dvs, sample.mask, read_noise_e=degradation.read_noise)
    sample.meta |= explicit | {"dvs_model": levels["dvs_model"], "force_night": levels["force_night"],
                               "scene_stream": SWEEP_STREAM} | {k: round(v, 6) for k, v in signal.items()}
    return sample


def _sweep_worker(job):
    set_name, index, seed, image_size = job
    return sweep_sample(set_name, index, seed=seed, image_size=image_size)


def _stored_sweep_record(path: Path, seed: int, image_size: int) -> dict:
    rec = json.loads(path.read_text())
    was = (rec.get("seed"), rec.get("image_size"), rec.get("scene_stream"))
    if was != (seed, image_size, SWEEP_STREAM):
        raise ValueError(f"write_sweep_set: {path} was written with seed / image size / scene stream {was}, "
                         f"now asked for {(seed, image_size, SWEEP_STREAM)}; use another root")
    return rec


def write_sweep_set(root: str | Path, set_name: str, n: int = SWEEP_SIZE, *, seed: int = 0,
                    image_size: int = 128, workers: int | None = None, progress: bool = True) -> int:
    """Generate and store the sweep test set of ``set_name`` (samples 0..n-1) under ``root``;
    resumable: samples already stored are skipped. Returns the number generated now."""
    from rgbdvs.synthetic.generate import run_jobs

    check_set(set_name, where="write_sweep_set")
    if n < 1:
        raise ValueError(f"write_sweep_set: n must be >= 1, got {n}")
    root = Path(root)
    meta_dir = root / SPLIT_DIR["test"] / "meta"
    ids = [file_id(split_spec(set_name, "test").town, i) for i in range(n)]
    todo = [i for i, fid in enumerate(ids) if not (meta_dir / f"{fid[:-4]}.json").exists()]
    jobs = [(set_name, i, seed, image_size) for i in todo]
    for sample in run_jobs(_sweep_worker, jobs, desc=f"sweep {set_name}", workers=workers, progress=progress):
        write_sample(root, sample)
    records = [_stored_sweep_record(meta_dir / f"{fid[:-4]}.json", seed, image_size) for fid in ids]
    write_split_index(root, set_name, "test", ids, records, image_size=image_size, seed=seed)
    return len(todo)
