"""Figures 3 and 4 of the paper, and image grids of samples. Functions return a matplotlib
``Figure`` built without pyplot (rendered by Agg on save), so no global backend is changed and
nothing accumulates in pyplot's registry. Such a figure has no inline display of its own: a
notebook shows it with ``show(figure)``, an ``IPython.display.Image`` of its PNG bytes (nbval
compares only the Image's text, never the bytes).

- Figure 3 is drawn from the runs' per-epoch CSV logs only (``log.csv`` of ``rgbdvs.train``).
- Figure 4 runs trained models on chosen test samples.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from rgbdvs.constants import CLASSES, MODALITY_CHANNELS, VIEW_LETTER, VIEWS
from rgbdvs.data import dataset_meta
from rgbdvs.encoding import mask_to_palette
from rgbdvs.fileio import atomic_write
from rgbdvs.batching import collate, model_inputs, to_device

DPI = 100
FIG3_PANELS = (("val_tm", "Validation total metric (TM)"), ("val_iou", "Validation segm. IoU"),
               ("val_mae", "Validation depth MAE"))
MODEL_COLOURS = {"A0": "tab:blue", "A1": "tab:orange", "W-Net": "tab:green"}



def png_bytes(figure: Figure, *, dpi: int = DPI) -> bytes:
    """The figure rendered to PNG (Agg), cropped to its content as ``savefig`` crops it."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    return buffer.getvalue()


def show(figure: Figure | str | Path, *, dpi: int = 60):
    """An ``IPython.display.Image`` of a figure (at ``dpi``, small enough to keep a notebook
    light), or of a PNG file where only the saved figure exists (e.g. committed results)."""
    from IPython.display import Image

    if isinstance(figure, (str, Path)):
        return Image(filename=str(figure))
    if not isinstance(figure, Figure):
        raise TypeError(f"show: expected a matplotlib Figure or a PNG path, got {type(figure).__name__}")
    return Image(data=png_bytes(figure, dpi=dpi))


def _as_frame(log) -> pd.DataFrame:
    return log if isinstance(log, pd.DataFrame) else pd.read_csv(log)


def differing_pixels(figure: Figure, png: str | Path) -> float:
    """The share of pixels that differ between ``figure`` rendered as ``save_png`` renders it and
    the saved ``png``; 1.0 when their sizes differ."""
    import cv2

    rendered = cv2.imdecode(np.frombuffer(png_bytes(figure, dpi=DPI), np.uint8), cv2.IMREAD_COLOR)
    saved = cv2.imread(str(png), cv2.IMREAD_COLOR)
    if saved is None:
        raise FileNotFoundError(f"differing_pixels: cannot read {png}")
    if rendered.shape != saved.shape:
        return 1.0
    return float((rendered != saved).any(axis=2).mean())


def save_png(fig: Figure, path: str | Path | None) -> Path | None:
    """``fig`` as PNG at DPI, atomically (a kill mid-write leaves the old PNG or none); None: no file."""
    if path is None:
        return None
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight"))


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
    save_png(fig, path)
    return fig


# --- Figure 4 -------------------------------------------------------------------------------


def dvs_image(dvs: np.ndarray) -> np.ndarray:
    """(2, H, W) positive/negative event maps → (H, W, 3) RGB: positive blue, negative red, on black."""
    out = np.zeros((*dvs.shape[1:], 3), dtype=np.float32)
    out[..., 2] = dvs[0] > 0.5
    out[..., 0] = dvs[1] > 0.5
    return out


def _matches(value: Any, wanted: Any) -> bool:
    return value in wanted if isinstance(wanted, (tuple, list, set, frozenset)) else value == wanted


def pick_sample(dataset, *, describe: str = "", **conditions: Any) -> int:
    """Index of the first sample whose meta matches all ``conditions`` (a value, or a tuple of
    accepted values: ``time_of_day=("morning", "noon", "evening")`` is "day"); falls back to the
    first sample matching the first condition, then to 0, printing a note."""
    metas = dataset_meta(dataset)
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
                _imshow(ax, image)
                if r == 0:
                    ax.set_title(VIEW_LETTER[view] if v else f"{title}\n{VIEW_LETTER[view]}", fontsize=8, loc="left" if not v else "center")
                if col == 0:
                    ax.set_ylabel(row_names[r], fontsize=8)
    fig.suptitle("Figure 4: inference on test samples (F front, L left, R right, B back; GT ground truth)", fontsize=9)
    fig.tight_layout()
    save_png(fig, path)
    return fig


def _figure4_of_picks(picked: Mapping[str, Mapping[str, Any]], tags: Sequence[Any], models: Sequence[str],
                      sample_of, model_of, *, device: str | torch.device) -> Figure:
    """Figure 4 of the ``picked`` samples (title → {"set", "index"}), each predicted by the lowest
    seed among ``tags`` of each of ``models`` trained on that sample's set, as the figure4 rule does."""
    tags = sorted(tags)
    samples, per_model = [], {m: [] for m in models}
    for title, entry in picked.items():
        set_name = entry["set"]
        samples.append((title, sample_of(set_name, int(entry["index"]), entry)))
        for model in models:
            runs = [t for t in tags if (t.set, t.model) == (set_name, model)]
            if not runs:
                raise KeyError(f"figure4_from_committed: no {model} run of set {set_name} in {sorted(map(str, tags))}")
            per_model[model].append(model_of(runs[0]))
    return figure4(per_model, samples, device=device)


# What names a generated sample and its conditions (floats such as ego_speed are rounded when stored).
_SAMPLE_IDENTITY = ("set", "split", "index", "seed", "image_size", "town", "region", "weather", "time_of_day",
                    "dvs_source")


def figure4_from_committed(results: str | Path, *, device: str | torch.device = "cpu") -> Figure:
    """Figure 4 rebuilt on a fresh clone from what a committed scale keeps in ``results``
    (``results/<scale>/``): the picked samples (``figure4_samples.json``) regenerated at the
    scale's generator settings, which equals reading them back from the written set, and the
    compact best weights (``runs/<tag>/best.compact.pt``) of the lowest committed seed of each
    paper model trained on every picked set. No data set is written and nothing is trained."""
    import json

    from rgbdvs.checkpoint import load_compact, model_from_checkpoint
    from rgbdvs.constants import PAPER_MODELS
    from rgbdvs.runs import RunTag, committed_runs
    from rgbdvs.scales import get_scale
    from rgbdvs.synthetic import generate_sample

    results = Path(results)
    scale = get_scale(results.name)
    picks_path = results / "figure4_samples.json"
    if not picks_path.is_file():
        raise FileNotFoundError(f"figure4_from_committed: {picks_path} is missing (the figure4 rule writes it)")
    picked = json.loads(picks_path.read_text())
    tags = [t for t in committed_runs(results / "runs") if (results / "runs" / str(t) / "best.compact.pt").is_file()]
    sets = {entry["set"] for entry in picked.values()}
    models = [m for m in PAPER_MODELS if all(any((t.set, t.model) == (s, m) for t in tags) for s in sets)]
    if not models:
        raise FileNotFoundError(f"figure4_from_committed: no paper model ({', '.join(PAPER_MODELS)}) has committed "
                                f"weights for set(s) {', '.join(sorted(sets))} under {results / 'runs'}")

    def sample_of(set_name: str, index: int, entry: Mapping[str, Any]) -> dict[str, Any]:
        sample = generate_sample(set_name, "test", index, seed=scale.data_seed, image_size=scale.image_size,
                                 degradation=scale.generator_settings()).to_tensors()
        picked_meta, meta = entry.get("meta", {}), sample["meta"]
        differ = {k: (picked_meta[k], meta[k]) for k in _SAMPLE_IDENTITY
                  if k in picked_meta and k in meta and str(picked_meta[k]) != str(meta[k])}
        if differ:
            raise ValueError(f"figure4_from_committed: test sample {index} of set {set_name} does not regenerate as "
                             f"{picks_path} recorded it: (recorded, regenerated) {differ}")
        return sample

    def model_of(tag: RunTag) -> torch.nn.Module:
        compact = load_compact(results / "runs" / str(tag) / "best.compact.pt", map_location=device)
        return model_from_checkpoint(compact, device=device)

    return _figure4_of_picks(picked, tags, models, sample_of, model_of, device=device)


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
                _imshow(ax, image)
                if r == 0:
                    ax.set_title(f"{weather} {kind}", fontsize=8)
                if c == 0 and k == 0:
                    ax.set_ylabel(time_of_day, fontsize=8)
    fig.suptitle(f"Set {set_name} {split} #{index}, {view} view, under every weather and time of day", fontsize=9)
    fig.tight_layout()
    save_png(fig, path)
    return fig


# --- image grids -------------------------------------------------------------------------------


def as_image(image: np.ndarray) -> np.ndarray:
    """One panel in a displayable form, from any of the package's image encodings:
    (2, H, W) DVS maps → blue/red RGB (``dvs_image``); (6, H, W) masks → CARLA palette;
    (3, H, W) CHW → HWC; (H, W, 3) and (H, W) pass through."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[0] == MODALITY_CHANNELS["dvs"]:
        return dvs_image(image.astype(np.float32) / (255.0 if image.dtype == np.uint8 else 1.0))
    if image.ndim == 3 and image.shape[0] == len(CLASSES) and image.shape[-1] != 3:
        return mask_to_palette(image)
    if image.ndim == 3 and image.shape[0] == 3 and image.shape[-1] != 3:
        return np.transpose(image, (1, 2, 0))
    if image.ndim == 2 or (image.ndim == 3 and image.shape[-1] == 3):
        return image
    raise ValueError(f"as_image: cannot show an image of shape {image.shape} "
                     "(expected (H, W), (H, W, 3), (3, H, W), (2, H, W) DVS or (6, H, W) mask)")


def _imshow(ax, image: np.ndarray) -> None:
    """One panel without ticks: grey maps on a fixed scale (0–255 for uint8, else 0–1), so
    the panels of a grid compare; float colour images clipped to [0, 1]."""
    image = as_image(image)
    if image.ndim == 2:
        ax.imshow(image, cmap="gray", vmin=0, vmax=255 if image.dtype == np.uint8 else 1)
    else:
        ax.imshow(image if image.dtype == np.uint8 else np.clip(image, 0, 1))
    ax.set_xticks([])
    ax.set_yticks([])


def image_grid(rows: Sequence[tuple[str, Sequence[np.ndarray]]], *, columns: Sequence[str],
               title: str = "", inches: float = 2.0, path: str | Path | None = None) -> Figure:
    """A grid of panels: ``rows`` are (label, one image per column), ``columns`` the column
    titles. Every image goes through ``as_image``, so a row may hold DVS maps or masks as stored."""
    for label, images in rows:
        if len(images) != len(columns):
            raise ValueError(f"image_grid: row {label!r} has {len(images)} images for {len(columns)} columns")
    fig = Figure(figsize=(inches * len(columns), inches * len(rows) + (0.3 if title else 0)))
    axes = fig.subplots(len(rows), len(columns), squeeze=False)
    for r, (label, images) in enumerate(rows):
        for c, image in enumerate(images):
            _imshow(axes[r, c], image)
            if r == 0:
                axes[r, c].set_title(columns[c], fontsize=9)
        axes[r, 0].set_ylabel(label, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, path)
    return fig


def view_grid(rows: Sequence[tuple[str, Sequence[np.ndarray]]], *, views: Sequence[str] = VIEWS,
              title: str = "", inches: float = 2.0, path: str | Path | None = None) -> Figure:
    """``image_grid`` with one column per camera view: each row is (label, a (V, …) stack)
    such as ``sample.rgb``, ``sample.dvs``, ``sample.seg_palette`` or ``sample.depth_gray``."""
    return image_grid(rows, columns=list(views), title=title, inches=inches, path=path)
