"""Per-view depth and segmentation PNGs for a split, plus per-sample metrics (``python -m rgbdvs predict``:
``rgbdvs.cli.predict``).

Output layout (our choice: the SPEC does not name the folders of the authors' predict.py), under
``--out`` for the split folder read (e.g. ``Te2``)::

    <out>/<folder>/pred_depth_<s>/<file_id>          8-bit CARLA log depth (as the dataset's depth_<s>)
    <out>/<folder>/pred_segmentation_<s>/<file_id>   colour mask, CARLA CityScapes palette
    <out>/<folder>/metrics.csv                       file_id, mae, iou, tm (one row per sample)

``<s>`` is the view suffix (f, l, ri, r). Checkpoints: rgbdvs ``best.pt``/``last.pt`` or the
authors' ``model_weights.pth`` (recognised by its keys; converted by ``rgbdvs.models.authors``).

``--images DIR`` predicts frames that have no split YAML and no labels: ``DIR/rgb_<s>/`` and
``DIR/dvs_<s>/`` (the authors' image folders) hold the same PNG names for every view; outputs go
to ``<out>/<DIR's name>/`` and metrics.csv lists the file ids only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from rgbdvs.constants import VIEW_SUFFIX, VIEWS
from rgbdvs.constants import SEG_THRESHOLD
from rgbdvs.encoding import mask_to_palette, unit_to_uint8
from rgbdvs.fileio import write_checked
from rgbdvs.metrics import per_sample_metrics

__all__ = ["FrameFolder", "load_any_checkpoint", "predict", "warn_if_not_committed_bytes"]


def load_any_checkpoint(path: str | Path, *, device: str = "cpu") -> torch.nn.Module:
    """An rgbdvs checkpoint (dict with "model" and "config") or the authors' state dict, in eval mode."""
    from rgbdvs.models.authors import is_authors_state_dict, load_authors_checkpoint
    from rgbdvs.checkpoint import COMPACT_FORMAT, load_checkpoint, load_compact, model_from_checkpoint, read_torch_file

    path = Path(path)
    obj = read_torch_file(path)  # either format: an rgbdvs checkpoint dict or the authors' bare state dict
    if is_authors_state_dict(obj):
        return load_authors_checkpoint(path).to(device)
    if isinstance(obj, dict) and "model" in obj and "config" in obj:
        # a committed run's float16 best.compact.pt, or a full best.pt / last.pt
        read = load_compact if obj.get("format") == COMPACT_FORMAT else load_checkpoint
        try:
            return model_from_checkpoint(read(path, map_location=device), device=device)
        except (RuntimeError, KeyError) as exc:  # load_state_dict mismatch, unknown model name
            raise ValueError(f"{path}: checkpoint does not fit its model {obj['config'].get('model')!r}: {exc}") from exc
    keys = list(obj)[:5] if isinstance(obj, dict) else type(obj).__name__
    raise ValueError(f"{path}: neither an rgbdvs checkpoint (keys 'model', 'config') nor the authors' A0/A1 "
                     f"state dict (conv0_0_bgr_f…, conv_neck…); first keys: {keys}")


class FrameFolder:
    """Unlabelled frames of the four views, ``rgb_<s>/`` and ``dvs_<s>/`` PNGs under ``root``, as
    predict's samples: ``ids`` are the PNG names every view has (sorted); sizes are checked against
    the first RGB frame. ``channel_order`` as ``AuthorsLayoutDataset``'s."""

    def __init__(self, root: str | Path, *, channel_order: str = "rgb") -> None:
        from rgbdvs.data import PNG_IEND, DataFileError, MissingDataFile, check_channel_order, parse_png_header

        self.root = Path(root)
        self.channel_order = check_channel_order(channel_order, "FrameFolder")
        self.folder = self.root.resolve().name
        dirs = [self.root / f"{kind}_{VIEW_SUFFIX[view]}" for view in VIEWS for kind in ("rgb", "dvs")]
        absent = [d.name for d in dirs if not d.is_dir()]
        if absent:
            raise MissingDataFile(self.root, f"frame folder lacks {', '.join(absent)} (it needs rgb_<s>/ and dvs_<s>/ "
                                             f"for the views {', '.join(VIEW_SUFFIX[v] for v in VIEWS)})")
        names = [{p.name for p in d.glob("*.png")} for d in dirs]
        self.ids = sorted(set.intersection(*names))
        if not self.ids:
            raise DataFileError(self.root, "no PNG name is in every rgb_<s>/ and dvs_<s>/ folder")
        partial = sorted(set.union(*names) - set(self.ids))
        if partial:
            raise DataFileError(self.root, f"{len(partial)} frames lack a view or a modality, e.g. {partial[0]} is not "
                                           f"in {', '.join(d.name for d, n in zip(dirs, names) if partial[0] not in n)}")
        first = dirs[0] / self.ids[0]  # every frame is read (and checked) at its size
        data = first.read_bytes()
        header = parse_png_header(data[:33], data[-len(PNG_IEND):], first)
        self.size = (header.height, header.width)

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i: int) -> dict:
        from rgbdvs.data import read_dvs, read_rgb
        from rgbdvs.encoding import image_to_tensor

        if not 0 <= i < len(self.ids):
            raise IndexError(f"FrameFolder({self.root}): index {i} out of range {len(self.ids)}")
        fid = self.ids[i]
        rgb = [read_rgb(self.root / f"rgb_{VIEW_SUFFIX[v]}" / fid, self.size, self.channel_order) for v in VIEWS]
        dvs = [read_dvs(self.root / f"dvs_{VIEW_SUFFIX[v]}" / fid, self.size) for v in VIEWS]
        return {"rgb": torch.stack([torch.from_numpy(image_to_tensor(x)) for x in rgb]),
                "dvs": torch.stack([torch.from_numpy(image_to_tensor(x)) for x in dvs]),
                "meta": {"index": i, "file_id": fid}}


def _write_png(path: Path, image: np.ndarray) -> None:
    """Encode in memory, then write atomically and check the size (``fileio.write_checked``)."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode PNG for {path} (shape {image.shape})")
    write_checked(path, buf.tobytes())


@torch.no_grad()
def predict(model: torch.nn.Module, dataset, out: str | Path, *, device: str = "cpu",
            progress: bool = True) -> pd.DataFrame:
    """Predict every sample of ``dataset`` (an AuthorsLayoutDataset or a FrameFolder) at batch 1;
    write PNGs and metrics.csv (without metrics where the samples carry no labels)."""
    from rgbdvs.batching import collate, model_inputs, to_device

    folder = Path(out) / dataset.folder
    rows: list[dict[str, Any]] = []
    for i in tqdm(range(len(dataset)), desc=f"predict {dataset.folder}", disable=not progress):
        batch = to_device(collate([dataset[i]]), device)
        outputs = model(model_inputs(batch))
        fid = dataset.ids[i]
        for v, view in enumerate(VIEWS):
            s = VIEW_SUFFIX[view]
            depth = unit_to_uint8(outputs["depth"][0, v, 0].float().cpu().numpy())
            _write_png(folder / f"pred_depth_{s}" / fid, depth)
            mask = (outputs["seg"][0, v] > SEG_THRESHOLD).cpu().numpy().astype(np.uint8)
            _write_png(folder / f"pred_segmentation_{s}" / fid, cv2.cvtColor(mask_to_palette(mask), cv2.COLOR_RGB2BGR))
        row: dict[str, Any] = {"file_id": fid}
        if "depth" in batch and "seg" in batch:
            target = {"depth": batch["depth"].to(outputs["depth"].dtype), "seg": batch["seg"]}
            row.update({k: float(v[0]) for k, v in per_sample_metrics(outputs, target).items()})
        rows.append(row)
    table = pd.DataFrame(rows)
    write_checked(folder / "metrics.csv", table.to_csv(index=False).encode())
    return table


def warn_if_not_committed_bytes(path: str | Path) -> str | None:
    """A checkpoint that lies in a committed run folder (beside a manifest.json that lists it) but
    whose sha256 differs from the manifest's: the warning, else None."""
    import json

    from rgbdvs.checkpoint import sha256_of

    path = Path(path)
    manifest = path.parent / "manifest.json"
    try:
        recorded = json.loads(manifest.read_text())["files"][path.name]["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return None  # not a committed run's file (a damaged manifest is the workflow's to report: committed.check)
    found = sha256_of(path)
    if found == recorded:
        return None
    return (f"warning: {path} is not the file its run committed: sha256 {found[:16]}…, "
            f"{manifest} records {recorded[:16]}…")
