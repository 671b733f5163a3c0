"""``python -m rgbdvs predict`` on data_stub with tiny random models (rgbdvs and authors' checkpoints)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from test_authors import WIDTHS, AuthorsNet, randomized

from rgbdvs.__main__ import main
from rgbdvs.data import AuthorsLayoutDataset
from rgbdvs.encoding import palette_to_mask
from rgbdvs.metrics import per_sample_metrics
from rgbdvs.models import build_model
from rgbdvs.train import TrainConfig

STUB = Path(__file__).resolve().parents[1] / "data_stub"


def rgbdvs_checkpoint(path: Path) -> torch.nn.Module:
    config = TrainConfig(model="A1", model_options={"widths": WIDTHS})
    torch.manual_seed(0)
    model = build_model("A1", widths=WIDTHS).eval()
    torch.save({"model": model.state_dict(), "config": config.to_dict(), "epoch": 1, "val_tm": 1.0}, path)
    return model


def test_predict_writes_pngs_and_metrics_that_match_the_model(tmp_path):
    model = rgbdvs_checkpoint(tmp_path / "best.pt")
    assert main(["predict", "--checkpoint", str(tmp_path / "best.pt"), "--data", str(STUB), "--set", "A",
                 "--out", str(tmp_path / "pred"), "--quiet"]) == 0
    data = AuthorsLayoutDataset(STUB, ("A", "test"))
    table = pd.read_csv(tmp_path / "pred" / data.folder / "metrics.csv")
    assert list(table["file_id"].astype(str)) == data.ids
    sample = data[0]
    with torch.no_grad():
        out = model({k: sample[k][None] for k in ("rgb", "dvs")})
    expected = per_sample_metrics(out, {k: sample[k][None] for k in ("depth", "seg")})
    assert table["tm"][0] == pytest.approx(float(expected["tm"][0]), abs=1e-6)
    depth = cv2.imread(str(tmp_path / "pred" / data.folder / "pred_depth_ri" / data.ids[0]), cv2.IMREAD_UNCHANGED)
    assert depth.shape == (64, 64) and depth.dtype == np.uint8
    np.testing.assert_array_equal(depth, np.floor(np.clip(out["depth"][0, 2, 0].numpy(), 0, 1) * 255 + 0.5))
    seg = cv2.imread(str(tmp_path / "pred" / data.folder / "pred_segmentation_f" / data.ids[0]))[..., ::-1]
    on = (out["seg"][0, 0] > 0.5).numpy()
    mask = palette_to_mask(np.ascontiguousarray(seg))
    # the palette keeps the last class painted; a pixel the model marks for no class stays empty
    np.testing.assert_array_equal(mask.any(axis=0), on.any(axis=0))


def test_predict_takes_the_authors_weights(tmp_path):
    authors = randomized(AuthorsNet(dvs=True, widths=WIDTHS), seed=1)
    torch.save(authors.state_dict(), tmp_path / "model_weights.pth")
    assert main(["predict", "--checkpoint", str(tmp_path / "model_weights.pth"), "--data", str(STUB),
                 "--set", "B", "--out", str(tmp_path / "pred"), "--quiet"]) == 0
    assert len(pd.read_csv(tmp_path / "pred" / "Te1" / "metrics.csv")) == 2


def test_wrong_checkpoint_is_a_clear_error(tmp_path, capsys):
    torch.save({"fc.weight": torch.zeros(2)}, tmp_path / "other.pth")
    assert main(["predict", "--checkpoint", str(tmp_path / "other.pth"), "--data", str(STUB), "--out", str(tmp_path)]) == 2
    assert re.search(r"other\.pth: neither an rgbdvs checkpoint", capsys.readouterr().err)
    rgbdvs_checkpoint(tmp_path / "best.pt")
    ckpt = torch.load(tmp_path / "best.pt", weights_only=True)
    ckpt["config"]["model"] = "A0"  # A1 weights labelled A0
    torch.save(ckpt, tmp_path / "wrong.pt")
    assert main(["predict", "--checkpoint", str(tmp_path / "wrong.pt"), "--data", str(STUB), "--out", str(tmp_path)]) == 2
    assert re.search(r"wrong\.pt: checkpoint does not fit its model 'A0'", capsys.readouterr().err)


def test_predict_takes_a_committed_runs_compact_checkpoint(tmp_path):
    from rgbdvs.checkpoint import load_checkpoint, save_compact
    from rgbdvs.predict import load_any_checkpoint

    full = rgbdvs_checkpoint(tmp_path / "best.pt")
    save_compact(load_checkpoint(tmp_path / "best.pt"), tmp_path / "best.compact.pt")
    compact = load_any_checkpoint(tmp_path / "best.compact.pt")
    # float16 weights, rebuilt as a float32 model: equal to the full model's weights rounded to float16
    for (name, a), b in zip(full.state_dict().items(), compact.state_dict().values()):
        assert b.dtype == a.dtype, name
        if a.is_floating_point():
            torch.testing.assert_close(b, a.half().float(), rtol=0, atol=0)
    assert main(["predict", "--checkpoint", str(tmp_path / "best.compact.pt"), "--data", str(STUB), "--set", "A",
                 "--out", str(tmp_path / "pred"), "--quiet"]) == 0


def test_the_same_weights_give_the_same_compact_file(tmp_path):
    from rgbdvs.checkpoint import load_checkpoint, save_compact

    rgbdvs_checkpoint(tmp_path / "best.pt")
    checkpoint = load_checkpoint(tmp_path / "best.pt")
    # the manifest's sha256 must not change when a committed run is written again
    assert save_compact(checkpoint, tmp_path / "a.compact.pt") == save_compact(checkpoint, tmp_path / "b.compact.pt")


def _frame_folder(tmp_path: Path, data: AuthorsLayoutDataset) -> Path:
    """The test split's RGB and DVS frames of ``data`` copied into a bare folder: no YAML, no labels."""
    import shutil

    from rgbdvs.constants import VIEW_SUFFIX

    frames = tmp_path / "frames"
    for s in VIEW_SUFFIX.values():
        for kind in ("rgb", "dvs"):
            (frames / f"{kind}_{s}").mkdir(parents=True)
            for fid in data.ids:
                shutil.copy(data.base / f"{kind}_{s}" / fid, frames / f"{kind}_{s}" / fid)
    return frames


def test_predict_on_unlabelled_frames_equals_predict_on_the_dataset(tmp_path):
    rgbdvs_checkpoint(tmp_path / "best.pt")
    data = AuthorsLayoutDataset(STUB, ("A", "test"))
    frames = _frame_folder(tmp_path, data)
    common = ["predict", "--checkpoint", str(tmp_path / "best.pt"), "--quiet"]
    assert main([*common, "--data", str(STUB), "--set", "A", "--out", str(tmp_path / "labelled")]) == 0
    assert main([*common, "--images", str(frames), "--out", str(tmp_path / "bare")]) == 0
    bare = pd.read_csv(tmp_path / "bare" / "frames" / "metrics.csv")
    assert list(bare.columns) == ["file_id"] and list(bare["file_id"].astype(str)) == sorted(data.ids)
    written = sorted(p.relative_to(tmp_path / "labelled" / data.folder)
                     for p in (tmp_path / "labelled" / data.folder).rglob("*.png"))
    assert len(written) == 2 * 4 * len(data.ids)
    for rel in written:  # the same inputs give the same PNGs, byte for byte
        assert (tmp_path / "bare" / "frames" / rel).read_bytes() == (tmp_path / "labelled" / data.folder / rel).read_bytes()


def test_unlabelled_frames_that_lack_a_view_are_named(tmp_path):
    from rgbdvs.data import DataFileError, MissingDataFile
    from rgbdvs.predict import FrameFolder

    data = AuthorsLayoutDataset(STUB, ("A", "test"))
    frames = _frame_folder(tmp_path, data)
    (frames / "dvs_l" / data.ids[0]).unlink()
    with pytest.raises(DataFileError, match=rf"1 frames lack a view or a modality, e.g. {data.ids[0]} is not in dvs_l"):
        FrameFolder(frames)
    import shutil

    shutil.rmtree(frames / "rgb_r")
    with pytest.raises(MissingDataFile, match="frame folder lacks rgb_r"):
        FrameFolder(frames)
    with pytest.raises(SystemExit):  # --data or --images, not both
        main(["predict", "--checkpoint", "x", "--data", str(STUB), "--images", str(frames), "--out", str(tmp_path)])
