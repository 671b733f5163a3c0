"""The authors' checkpoints: conversion to MultiViewNet against an independent per-view model.

``AuthorsNet`` below is written from the facts in ``../shared/authors_checkpoint_keys.txt``
(module names, shapes, input list order, DVS-before-BGR concatenation), not from rgbdvs's
models: one module per view, modality and task, fed BGR with the front view /25 and the
others /255, returning the authors' list of 8 outputs.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from rgbdvs.models import from_authors_state_dict, load_authors_checkpoint
from rgbdvs.models.authors import authors_keys, infer_authors_arch

SUFFIXES = ("f", "l", "ri", "r")
KEYS_FILE = Path(__file__).resolve().parents[2] / "shared" / "authors_checkpoint_keys.txt"


class Block(nn.Module):
    """conv1/bn1 … conv<n>/bn<n>, each conv 3×3 then BN then ReLU (the authors' naming)."""

    def __init__(self, c_in: int, c_out: int, convs: int) -> None:
        super().__init__()
        self.convs = convs
        for k in range(1, convs + 1):
            setattr(self, f"conv{k}", nn.Conv2d(c_in if k == 1 else c_out, c_out, 3, padding=1))
            setattr(self, f"bn{k}", nn.BatchNorm2d(c_out))

    def forward(self, x):
        for k in range(1, self.convs + 1):
            x = F.relu(getattr(self, f"bn{k}")(getattr(self, f"conv{k}")(x)))
        return x


def up(x):
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


class AuthorsNet(nn.Module):
    """Independent per-view A0/A1 with the authors' module names; input: their list of 8 tensors."""

    def __init__(self, dvs: bool, widths=(8, 16, 32, 64, 128)) -> None:
        super().__init__()
        w0, w1, w2, w3, w4 = widths
        self.mods = ("dvs", "bgr") if dvs else ("bgr",)  # the authors' concatenation order
        for m in self.mods:
            for s in SUFFIXES:
                setattr(self, f"conv0_0_{m}_{s}", Block(2 if m == "dvs" else 3, w0, 2))
                setattr(self, f"conv1_0_{m}_{s}", Block(w0, w1, 2))
                setattr(self, f"conv2_0_{m}_{s}", Block(w1, w2, 2))
            setattr(self, f"conv3_0_{m}", Block(4 * w2, w3, 3))
        M = len(self.mods)
        self.conv_neck = Block(M * w3, w4, 3)
        for t in ("dep", "seg"):
            setattr(self, f"conv3_0_{t}", Block(w4 + M * w3, w3, 3))
            for s in SUFFIXES:
                setattr(self, f"conv2_1_{t}_{s}", Block(w3 + M * w2, w2, 2))
                setattr(self, f"conv1_2_{t}_{s}", Block(w2 + M * w1, w1, 2))
                setattr(self, f"conv0_3_{t}_{s}", Block(w1 + M * w0, w0, 2))
                setattr(self, f"final_{t}_{s}", nn.Conv2d(w0, 1 if t == "dep" else 6, 1))
        self.drop = nn.Dropout(0.5)

    def forward(self, inputs):
        x_in = {"dvs": inputs[0:4], "bgr": inputs[4:8]}
        skips, fused = {}, {}
        for m in self.mods:
            pooled = []
            for i, s in enumerate(SUFFIXES):
                x0 = getattr(self, f"conv0_0_{m}_{s}")(x_in[m][i])
                x1 = getattr(self, f"conv1_0_{m}_{s}")(F.max_pool2d(x0, 2))
                x2 = getattr(self, f"conv2_0_{m}_{s}")(F.max_pool2d(x1, 2))
                skips[m, s] = (x0, x1, x2)
                pooled.append(F.max_pool2d(x2, 2))
            fused[m] = self.drop(getattr(self, f"conv3_0_{m}")(torch.cat(pooled, 1)))
        neck = self.drop(self.conv_neck(torch.cat([F.max_pool2d(fused[m], 2) for m in self.mods], 1)))
        outs = {}
        for t in ("dep", "seg"):
            task = self.drop(getattr(self, f"conv3_0_{t}")(torch.cat([up(neck), *(fused[m] for m in self.mods)], 1)))
            for s in SUFFIXES:
                y = task
                for name, level in (("conv2_1", 2), ("conv1_2", 1), ("conv0_3", 0)):
                    y = getattr(self, f"{name}_{t}_{s}")(torch.cat([up(y), *(skips[m, s][level] for m in self.mods)], 1))
                y = getattr(self, f"final_{t}_{s}")(y)
                outs[t, s] = torch.relu(y) if t == "dep" else torch.sigmoid(y)
        return [outs["dep", s] for s in SUFFIXES] + [outs["seg", s] for s in SUFFIXES]


def randomized(net: nn.Module, seed: int) -> nn.Module:
    """Random weights and BatchNorm statistics, so that every tensor's placement matters."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in net.state_dict().items():
            if name.endswith("num_batches_tracked"):
                t.fill_(7)
            elif name.endswith("running_var") or (".bn" in name and name.endswith(".weight")):
                t.copy_(0.5 + torch.rand(t.shape, generator=g, dtype=t.dtype))
            else:
                t.copy_(0.3 * torch.randn(t.shape, generator=g, dtype=t.dtype))
    return net


def inputs(seed: int, size: int = 16, batch: int = 2):
    """rgbdvs's inputs (RGB, /255) and the same images in the authors' form (BGR, front /25)."""
    g = torch.Generator().manual_seed(seed)
    rgb_u8 = torch.randint(0, 256, (batch, 4, 3, size, size), generator=g).double()
    dvs = (torch.rand(batch, 4, 2, size, size, generator=g, dtype=torch.float64) > 0.7).double()
    ours = {"rgb": rgb_u8 / 255, "dvs": dvs}
    bgr = [rgb_u8[:, v].flip(1) / (25.0 if v == 0 else 255.0) for v in range(4)]
    theirs = [dvs[:, v] for v in range(4)] + bgr
    return ours, theirs


def as_list(out):
    return [out["depth"][:, v] for v in range(4)] + [out["seg"][:, v] for v in range(4)]


WIDTHS = (2, 3, 4, 5, 6)  # distinct widths: a wrong split of a fused input cannot pass


@pytest.mark.parametrize("arch", ["A0", "A1"])
def test_converted_model_matches_the_authors_model_in_float64(arch):
    authors = randomized(AuthorsNet(dvs=arch == "A1", widths=WIDTHS).double(), seed=1).eval()
    ours_model = from_authors_state_dict(authors.state_dict(), arch, dtype=torch.float64).eval()
    x_ours, x_theirs = inputs(seed=2)
    with torch.no_grad():
        expected, got = authors(x_theirs), as_list(ours_model(x_ours))
    scale = max(e.abs().max().item() for e in expected)
    assert scale > 1e-3  # a dead network would match trivially
    for e, o in zip(expected, got):
        torch.testing.assert_close(o, e, rtol=0, atol=1e-10)


def test_without_the_scale_fold_the_front_view_must_be_fed_over_25():
    authors = randomized(AuthorsNet(dvs=True, widths=WIDTHS).double(), seed=3).eval()
    model = from_authors_state_dict(authors.state_dict(), "A1", front_scale_fold=False, dtype=torch.float64)
    folded = from_authors_state_dict(authors.state_dict(), "A1", dtype=torch.float64)
    x_ours, x_theirs = inputs(seed=4)
    front_25 = dict(x_ours, rgb=x_ours["rgb"].clone())
    front_25["rgb"][:, 0] *= 255.0 / 25.0
    with torch.no_grad():
        expected = authors(x_theirs)
        for e, o in zip(expected, as_list(model(front_25))):
            torch.testing.assert_close(o, e, rtol=0, atol=1e-10)
        # fed /255 everywhere, the unfolded model differs: the fold matters
        assert (model(x_ours)["depth"] - folded(x_ours)["depth"]).abs().max() > 1e-6
    # the fold scales the front's first conv weight by 255/25 and leaves its bias alone
    w_fold, w_plain = folded.encoders.rgb[0][0].weight, model.encoders.rgb[0][0].weight
    w0 = WIDTHS[0]
    torch.testing.assert_close(w_fold[:w0], w_plain[:w0] * 10.2, rtol=1e-14, atol=0)
    torch.testing.assert_close(w_fold[w0:], w_plain[w0:], rtol=0, atol=0)
    torch.testing.assert_close(folded.encoders.rgb[0][0].bias, model.encoders.rgb[0][0].bias, rtol=0, atol=0)


def test_training_mode_batch_statistics_also_match():
    # In train mode BatchNorm normalises with batch statistics: the folded conv gives the same
    # conv outputs, hence the same statistics. Dropout is off on both sides for this.
    authors = randomized(AuthorsNet(dvs=True, widths=WIDTHS).double(), seed=5).train()
    authors.drop.p = 0.0
    model = from_authors_state_dict(authors.state_dict(), "A1", dtype=torch.float64, dropout=0.0).train()
    x_ours, x_theirs = inputs(seed=6, batch=3)
    with torch.no_grad():
        for e, o in zip(authors(x_theirs), as_list(model(x_ours))):
            torch.testing.assert_close(o, e, rtol=0, atol=1e-10)
    torch.testing.assert_close(model.encoders.rgb[0][1].running_mean[: WIDTHS[0]],
                               authors.conv0_0_bgr_f.bn1.running_mean, rtol=0, atol=1e-12)


@pytest.mark.parametrize("arch, entries, params", [("A0", 604, 1_351_260), ("A1", 793, 1_816_860)])
def test_full_size_key_set_and_parameter_count_are_the_authors(arch, entries, params):
    authors = AuthorsNet(dvs=arch == "A1")
    sd = authors.state_dict()
    assert len(sd) == entries and set(sd) == set(authors_keys(arch))
    assert sum(p.numel() for p in authors.parameters()) == params
    model = from_authors_state_dict(sd, arch)
    assert sum(p.numel() for p in model.parameters()) == params
    assert infer_authors_arch(sd) == arch
    if KEYS_FILE.is_file():  # the shared fact file, when this checkout sits beside it
        lines = KEYS_FILE.read_text().split(f"## {arch}:")[1].split("##")[0].splitlines()[1:]  # after the header
        listed = {line.split()[0]: line.split(" ", 1)[1] for line in lines if line.strip()}
        assert set(listed) == set(sd)
        assert all(listed[k] == str(tuple(v.shape)) for k, v in sd.items())


def test_path_form_infers_the_architecture_and_names_the_file_on_errors(tmp_path):
    authors = randomized(AuthorsNet(dvs=False, widths=WIDTHS).double(), seed=7).eval()
    path = tmp_path / "model_weights.pth"
    torch.save(authors.state_dict(), path)
    model = load_authors_checkpoint(path, dtype=torch.float64)
    assert model.modalities == ("rgb",)
    x_ours, x_theirs = inputs(seed=8)
    with torch.no_grad():
        torch.testing.assert_close(model(x_ours)["seg"][:, 2], authors(x_theirs)[6], rtol=0, atol=1e-10)

    broken = dict(authors.state_dict())
    del broken["conv_neck.conv2.weight"]
    broken["extra.weight"] = torch.zeros(1)
    torch.save(broken, path)
    with pytest.raises(KeyError, match=r"model_weights\.pth.*conv_neck\.conv2\.weight.*extra\.weight"):
        load_authors_checkpoint(path)
    with pytest.raises(KeyError, match="A1"):  # an A0 checkpoint asked for as A1
        from_authors_state_dict(authors.state_dict(), "A1")
    bad_shape = dict(authors.state_dict())
    bad_shape["conv0_0_bgr_l.conv2.weight"] = torch.zeros(2, 3, 3, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"x\.pth: conv0_0_bgr_l\.conv2\.weight has shape \(2, 3, 3, 3\).*encoders\.rgb\.0\.3\.weight"):
        from_authors_state_dict(bad_shape, "A0", source="x.pth")
