"""Figures 3 and 4 of the paper. Nothing is shown: functions return a matplotlib ``Figure``
built without pyplot (rendered by Agg on save), so no global backend is changed, nothing
accumulates in pyplot's registry, and a notebook displays the returned figure once.

- Figure 3 is drawn from the runs' per-epoch CSV logs only (``log.csv`` of ``rgbdvs.train``).
- Figure 4 runs trained models on chosen test samples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from rgbdvs.constants import VIEW_LETTER, VIEWS
from rgbdvs.encoding import mask_to_palette
from rgbdvs.batching import collate, model_inputs, to_device

DPI = 100
FIG3_PANELS = (("val_tm", "Validation total metric (TM)"), ("val_iou", "Validation segm. IoU"),
               ("val_mae", "Validation depth MAE"))
MODEL_COLOURS = {"A0": "tab:blue", "A1": "tab:orange", "W-Net": "tab:green"}



def _as_frame(log) -> pd.DataFrame:
    return log if isinstance(log, pd.DataFrame) else pd.read_csv(log)


def _save(fig, path: str | Path | None) -> None:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI, bbox_inches="tight")


def figure3(logs: Mapping[tuple[str, str], Sequence[Any] | Any], *, path: str | Path | None = None):
    """Validation TM, IoU and MAE per epoch; rows = sets, columns = metrics; one curve per
    (model, seed) with a black × at that curve's best epoch (lowest validation TM).

    ``logs`` maps (set name, model name) — e.g. ("A", "A1") — to one log or a list of logs
    (one per seed), each a DataFrame or a path to a ``log.csv``. With several seeds each seed is
    drawn thin. Every line has gid "<set>/<model>/<seed position>", each × "best:<same>".
    """
    sets = sorted({s for s, _ in logs})
    fig = Figure(figsize=(4.2 * len(FIG3_PANELS), 3.2 * len(sets)))
    axes = fig.subplots(len(sets), len(FIG3_PANELS), squeeze=False)
    for (set_name, model), entry in logs.items():
        entries = list(entry) if isinstance(entry, (list, tuple)) else [entry]
        r = sets.index(set_name)
        for k, log in enumerate(entries):
            log = _as_frame(log)
            best = log.loc[log["val_tm"].idxmin()]
            for c, (column, title) in enumerate(FIG3_PANELS):
                ax = axes[r, c]
                ax.plot(log["epoch"], log[column], color=MODEL_COLOURS.get(model), lw=0.8 if len(entries) > 1 else 1.5,
                        alpha=0.8 if len(entries) > 1 else 1.0, label=model if k == 0 else None,
                        gid=f"{set_name}/{model}/{k}")
                ax.plot([best["epoch"]], [best[column]], "x", color="black", ms=7, mew=2, gid=f"best:{set_name}/{model}/{k}")
                ax.set_title(f"Set {set_name}: {title}", fontsize=9)
                ax.set_xlabel("epoch")
    for ax in axes.flat:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    fig.suptitle("Figure 3: validation during training (× = best epoch by validation TM)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    return fig


# --- Figure 4 -------------------------------------------------------------------------------


def dvs_image(dvs: np.ndarray) -> np.ndarray:
    """(2, H, W) positive/negative event maps → (H, W, 3) RGB: positive blue, negative red, on black."""
    out = np.zeros((*dvs.shape[1:], 3), dtype=np.float32)
    out[..., 2] = dvs[0] > 0.5
    out[..., 0] = dvs[1] > 0.5
    return out


def sample_meta(dataset) -> list[dict[str, Any]]:
    """Every sample's meta without reading images where the dataset allows it: a list
    ``dataset.meta``, or AuthorsLayoutDataset's metadata table keyed by ``dataset.ids``."""
    meta = getattr(dataset, "meta", None)
    if isinstance(meta, dict) and meta and hasattr(dataset, "ids"):
        return [dict(meta.get(fid, {})) for fid in dataset.ids]
    if isinstance(meta, (list, tuple)):
        return list(meta)
    return [dataset[i]["meta"] for i in range(len(dataset))]


def _matches(value: Any, wanted: Any) -> bool:
    return value in wanted if isinstance(wanted, (tuple, list, set, frozenset)) else value == wanted


def pick_sample(dataset, *, describe: str = "", **conditions: Any) -> int:
    """Index of the first sample whose meta matches all ``conditions`` (a value, or a tuple of
    accepted values: ``time_of_day=("morning", "noon", "evening")`` is "day"); falls back to the
    first sample matching the first condition, then to 0, printing a note."""
    metas = sample_meta(dataset)
    for i, meta in enumerate(metas):
        if all(_matches(meta.get(k), v) for k, v in conditions.items()):
            return i
    what = describe or conditions
    first_key = next(iter(conditions), None)
    for i, meta in enumerate(metas):
        if first_key is not None and _matches(meta.get(first_key), conditions[first_key]):
            print(f"figure 4: no {what} sample matches all of {conditions}; using sample {i} "
                  f"({first_key}={meta.get(first_key)!r})")
            return i
    print(f"figure 4: no {what} sample matches {conditions}; using sample 0")
    return 0


@torch.inference_mode()
def predict(model: torch.nn.Module, sample: dict[str, Any], *, device: str | torch.device = "cpu") -> dict[str, np.ndarray]:
    """One sample through ``model`` (eval mode): {"depth": (V,1,H,W), "seg": (V,6,H,W)} numpy."""
    model = model.to(device).eval()
    outputs = model(model_inputs(to_device(collate([sample]), device)))
    return {k: v[0].float().cpu().numpy() for k, v in outputs.items()}


def figure4(
    models: Mapping[str, torch.nn.Module | Sequence[torch.nn.Module]],
    samples: Sequence[tuple[str, dict[str, Any]]],
    *,
    device: str | torch.device = "cpu",
    path: str | Path | None = None,
):
    """Qualitative grid: per sample a block of 4 view columns (F, L, R, B); rows RGB, DVS,
    GT depth, each model's depth, GT seg, each model's seg. ``samples`` are (title, sample).
    A model entry may be a list with one model per sample (e.g. each trained on that sample's
    set). Models predict here; seg is shown thresholded at 0.5 in the CARLA palette."""
    preds = {}
    for name, entry in models.items():
        per_sample = list(entry) if isinstance(entry, (list, tuple)) else [entry] * len(samples)
        if len(per_sample) != len(samples):
            raise ValueError(f"figure4: {name} has {len(per_sample)} models for {len(samples)} samples")
        preds[name] = [predict(m, s, device=device) for m, (_, s) in zip(per_sample, samples)]
    row_names = ["RGB", "DVS", "GT depth", *(f"{n} depth" for n in models), "GT seg", *(f"{n} seg" for n in models)]
    n_views = len(VIEWS)
    fig = Figure(figsize=(1.3 * n_views * len(samples), 1.3 * len(row_names)))
    axes = fig.subplots(len(row_names), n_views * len(samples), squeeze=False)
    for b, (title, sample) in enumerate(samples):
        tensors = {k: np.asarray(sample[k], dtype=np.float32) for k in ("rgb", "dvs", "depth", "seg")}
        for v, view in enumerate(VIEWS):
            col = b * n_views + v
            images = [np.transpose(tensors["rgb"][v], (1, 2, 0)), dvs_image(tensors["dvs"][v]), tensors["depth"][v, 0]]
            images += [preds[n][b]["depth"][v, 0] for n in models]
            images += [mask_to_palette(tensors["seg"][v])] + [mask_to_palette(preds[n][b]["seg"][v]) for n in models]
            for r, image in enumerate(images):
                ax = axes[r, col]
                if image.ndim == 2:
                    ax.imshow(image, cmap="gray", vmin=0, vmax=1)
                else:
                    ax.imshow(np.clip(image, 0, 1) if image.dtype != np.uint8 else image)
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0:
                    ax.set_title(VIEW_LETTER[view] if v else f"{title}\n{VIEW_LETTER[view]}", fontsize=8, loc="left" if not v else "center")
                if col == 0:
                    ax.set_ylabel(row_names[r], fontsize=8)
    fig.suptitle("Figure 4: inference on test samples (F front, L left, R right, B back; GT ground truth)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    return fig


# --- the synthetic data across conditions -----------------------------------------------------


def conditions_grid(set_name: str = "A", split: str = "test", index: int = 1, *, seed: int = 0,
                    image_size: int = 128, view: str = "front", path: str | Path | None = None):
    """One scene rendered under every weather × time of day: RGB above DVS, one view.

    Only the conditions change (geometry, motion and sensor noise seed stay), so the grid
    shows what weather and light do to each sensor.
    """
    import dataclasses

    from rgbdvs.synthetic import render_sample, sample_scene
    from rgbdvs.synthetic.scene import TIMES_OF_DAY, WEATHERS

    scene, meta = sample_scene(set_name, split, index, seed=seed)
    v = VIEWS.index(view)
    fig = Figure(figsize=(1.6 * 2 * len(WEATHERS), 1.6 * len(TIMES_OF_DAY)))
    axes = fig.subplots(len(TIMES_OF_DAY), 2 * len(WEATHERS), squeeze=False)
    for r, time_of_day in enumerate(TIMES_OF_DAY):
        for c, weather in enumerate(WEATHERS):
            changed = dataclasses.replace(scene, weather=weather, time_of_day=time_of_day,
                                          visibility_m=60.0 if weather == "foggy" else None)
            sample = render_sample(changed, meta, image_size=image_size, noise_seed=0)
            for k, (image, kind) in enumerate(((sample.rgb[v], "RGB"), (dvs_image(sample.dvs[v]), "DVS"))):
                ax = axes[r, 2 * c + k]
                ax.imshow(image)
                ax.set_xticks([]); ax.set_yticks([])
                if r == 0:
                    ax.set_title(f"{weather} {kind}", fontsize=8)
                if c == 0 and k == 0:
                    ax.set_ylabel(time_of_day, fontsize=8)
    fig.suptitle(f"Set {set_name} {split} #{index}, {view} view, under every weather and time of day", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    return fig
