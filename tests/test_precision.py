"""rgbdvs.precision: bf16 autocast with float32 master weights; fp32 leaves everything alone. And the
precision each run of a scale trains and is tested in (``Scale.precision_of``), which its key records."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from pipeline import Machine
from standins import TINY, install_scales
from torch import nn

from rgbdvs import partial, precision
from rgbdvs.__main__ import parser
from rgbdvs.committed import run_key
from rgbdvs.models import build_model
from rgbdvs.runs import RunTag
from rgbdvs.scales import get_scale
from rgbdvs.train import TrainConfig


def _inputs(batch: int = 2, size: int = 32, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"rgb": torch.rand(batch, 4, 3, size, size, generator=g),
            "dvs": (torch.rand(batch, 4, 2, size, size, generator=g) > 0.9).float()}


def test_bf16_conv_outputs_are_bfloat16_and_master_weights_stay_float32():
    torch.manual_seed(0)
    conv = nn.Conv2d(3, 8, 3, padding=1)
    x = torch.rand(2, 3, 16, 16)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # on CPUs without fast bf16
        with precision.autocast("cpu", "bf16"):
            y = conv(x)
    assert y.dtype == torch.bfloat16
    assert conv.weight.dtype == torch.float32 and conv.bias.dtype == torch.float32
    # The bf16 result is the float32 conv to bfloat16 accuracy (8 bits of mantissa).
    torch.testing.assert_close(y.float(), conv(x), rtol=3e-2, atol=3e-2)


@pytest.mark.filterwarnings("ignore:precision 'bf16' on cpu")  # native kernels on a CPU without fast bf16
@pytest.mark.parametrize("kernels", precision.BF16_KERNELS)
def test_bf16_training_step_keeps_float32_weights_grads_and_optimizer_state(kernels, monkeypatch):
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, kernels)
    torch.manual_seed(0)
    model = build_model("A1", widths=(4, 4, 4, 8, 8)).train()
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9)
    with precision.autocast("cpu", "bf16"):
        out = model(_inputs())
    assert out["seg"].dtype == torch.bfloat16
    loss = out["seg"].float().mean() + out["depth"].float().mean()
    assert loss.dtype == torch.float32
    loss.backward()
    optimizer.step()
    for name, p in model.named_parameters():
        assert p.dtype == torch.float32, name
        assert p.grad.dtype == torch.float32, name
        assert optimizer.state[p]["momentum_buffer"].dtype == torch.float32, name
    for name, b in model.named_buffers():
        assert b.dtype in (torch.float32, torch.int64), name


def test_fp32_context_gives_exactly_the_outputs_of_no_context():
    torch.manual_seed(0)
    model = build_model("A1", widths=(4, 4, 4, 8, 8)).eval()
    x = _inputs()
    with torch.no_grad():
        plain = model(x)
        with precision.autocast("cpu", "fp32"):
            inside = model(x)
    for key in plain:
        assert inside[key].dtype == torch.float32
        assert torch.equal(plain[key], inside[key]), key


@pytest.mark.parametrize("name", ["fp16", "bfloat16", "FP32", ""])
def test_bad_precision_names_raise_listing_the_allowed_ones(name):
    with pytest.raises(ValueError, match=r"fp32.*bf16"):
        precision.autocast("cpu", name)
    with pytest.raises(ValueError, match=r"fp32.*bf16"):
        TrainConfig(precision=name)


def test_has_fast_bf16_follows_the_cpu_flags(monkeypatch):
    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"sse2", "avx2"}))
    assert precision.has_fast_bf16("cpu") is False
    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"sse2", "amx_bf16"}))
    assert precision.has_fast_bf16("cpu") is True
    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"avx512_bf16"}))
    assert precision.has_fast_bf16("cpu") is True


def test_bf16_without_fast_hardware_warns_once_in_one_line(monkeypatch):
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "native")  # torch's own (slow) kernels asked for
    monkeypatch.setattr(precision, "has_fast_bf16", lambda device="cpu": False)
    monkeypatch.setattr(precision, "_warned", set())
    with pytest.warns(RuntimeWarning, match="no fast bfloat16") as record:
        with precision.autocast("cpu", "bf16"):
            pass
    assert len(record) == 1 and "\n" not in str(record[0].message)
    with _no_warning():
        with precision.autocast("cpu", "bf16"):
            pass


class _no_warning:
    """Fail if a warning is raised inside the block."""

    def __enter__(self):
        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("error")
        return self

    def __exit__(self, *exc):
        return self._catch.__exit__(*exc)


def test_bf16_training_run_records_precision_and_keeps_float32_checkpoints(tmp_path, tiny_model):
    from standins import RandomSamples, tiny_config

    from rgbdvs.train import train

    config = tiny_config(precision="bf16", max_epochs=2)
    result = train(config, RandomSamples(8, seed=0), RandomSamples(4, seed=1), tmp_path)
    for path in (result.best_checkpoint, result.last_checkpoint):
        ckpt = torch.load(path, weights_only=True)
        assert ckpt["config"]["precision"] == "bf16"
        assert all(t.dtype == torch.float32 for t in ckpt["model"].values() if t.is_floating_point())
    assert result.log["train_total"].notna().all() and result.log["val_tm"].notna().all()


@pytest.mark.parametrize("model", ["A0", "A1", "W-Net"])
def test_the_precision_asked_reaches_the_train_config_and_the_run_key(model):
    scale, tag = get_scale("ci"), RunTag("A", model, 0)
    assert [scale.train_config(model, 0, precision=p).precision for p in ("fp32", "bf16")] == ["fp32", "bf16"]
    fp32, bf16 = (run_key(scale, tag, p) for p in ("fp32", "bf16"))
    assert partial.run_folder(Path("runs"), scale, tag, "fp32") != partial.run_folder(Path("runs"), scale, tag, "bf16")
    assert (fp32["train"].pop("precision"), bf16["train"].pop("precision")) == ("fp32", "bf16")
    assert fp32 == bf16  # precision is the only difference


def test_a_scale_may_fix_w_nets_precision_whatever_is_asked():
    converged, wnet, a1 = get_scale("converged"), RunTag("A", "W-Net", 0), RunTag("A", "A1", 0)
    assert converged.wnet_precision == "fp32" and get_scale("ci").wnet_precision is None
    for p in ("fp32", "bf16"):
        assert converged.precision_of("W-Net", p) == converged.train_config("W-Net", 0, precision=p).precision == "fp32"
        assert converged.precision_of("A1", p) == converged.train_config("A1", 0, precision=p).precision == p
    assert run_key(converged, wnet, "bf16") == run_key(converged, wnet, "fp32")  # one run, whatever is asked
    assert run_key(converged, a1, "bf16") != run_key(converged, a1, "fp32")


@pytest.mark.parametrize("name", ["converged_night3", "converged_night10"])
@pytest.mark.parametrize("model", ["A0", "A1"])
def test_the_darker_night_scales_train_and_test_every_run_in_fp32_whatever_is_asked(name, model):
    dark, converged, tag = get_scale(name), get_scale("converged"), RunTag("A", model, 0)
    for p in ("fp32", "bf16"):
        assert dark.precision_of(model, p) == dark.train_config(model, 0, precision=p).precision == "fp32"
        assert converged.precision_of(model, p) == p  # their baseline scale: the precision asked
    assert run_key(dark, tag, "bf16") == run_key(dark, tag, "fp32")


@pytest.mark.parametrize("field", ["precision", "wnet_precision"])
def test_a_scales_precision_must_be_none_or_a_known_one(field):
    with pytest.raises(ValueError, match=f"Scale 'ci': {field} must be None, 'fp32' or 'bf16', got 'fp16'"):
        replace(get_scale("ci"), **{field: "fp16"})


RUN = ["--scale", "ci", "--run", "A_A1_seed0"]
VERB_ARGUMENTS = {"train": ["--out", "o"], "evaluate": [*RUN, "--checkpoint", "c", "--data", "d", "--out", "o"],
                  "commit": [*RUN, "--train-dir", "t", "--eval-dir", "e", "--results", "r"]}


@pytest.mark.parametrize("verb", sorted(VERB_ARGUMENTS))
def test_the_run_verbs_take_fp32_or_bf16_and_default_to_fp32(verb):
    def parse(*precision):
        return parser().parse_args([verb, *VERB_ARGUMENTS[verb], *precision])

    assert parse("--precision", "bf16").precision == "bf16" and parse().precision == "fp32"
    with pytest.raises(SystemExit):
        parse("--precision", "fp16")


@pytest.mark.filterwarnings("ignore:precision 'bf16' on cpu")  # native kernels on a CPU without fast bf16
def test_the_verbs_train_test_and_commit_each_run_in_its_scales_precision(tmp_path, tiny_models, monkeypatch):
    """bf16 asked of a scale that fixes W-Net's precision: A1 trains, is timed and is committed in
    bf16, W-Net in fp32, each committed under the key of what it was made with."""
    scale = replace(TINY, name="tiny_wnet_fp32", wnet_precision="fp32")
    install_scales(monkeypatch, scale)
    machine = Machine(tmp_path, scale, precision="bf16")
    machine.write_data("A")
    for tag, made_in in ((RunTag("A", "A1", 0), "bf16"), (RunTag("A", "W-Net", 0), "fp32")):
        machine.train(tag)
        machine.evaluate(tag)
        manifest = json.loads((machine.commit(tag) / "manifest.json").read_text())
        assert torch.load(machine.train_dir(tag) / "best.pt", weights_only=True)["config"]["precision"] == made_in
        assert json.loads((machine.eval_dir(tag) / "fps.json").read_text())["precision"] == made_in
        assert manifest["key"] == json.loads(json.dumps(run_key(scale, tag, "bf16")))
        assert manifest["key"]["train"]["precision"] == manifest["committed_on"]["precision"] == made_in


# --- bf16 by float32 kernels (precision.Bf16Operands) --------------------------------------------


def _bf16(t: torch.Tensor) -> torch.Tensor:
    return t.to(torch.bfloat16).double()


def _ulps_apart(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """How many bfloat16 steps (at b's magnitude) lie between two bfloat16-valued tensors."""
    a, b = a.double(), b.double()
    step = torch.ldexp(torch.ones_like(b), torch.frexp(b.abs().clamp_min(1e-30))[1] - 8)  # 8 significant bits
    return (a - b).abs() / step


LAYERS = {  # op → (args builder) on a fixed generator
    "conv2d": lambda g: (torch.nn.functional.conv2d,
                         (torch.randn(2, 8, 12, 12, generator=g), torch.randn(16, 4, 3, 3, generator=g) * 0.2,
                          torch.randn(16, generator=g)), {"padding": 1, "groups": 2}),
    "linear": lambda g: (torch.nn.functional.linear,
                         (torch.randn(5, 40, generator=g), torch.randn(7, 40, generator=g),
                          torch.randn(7, generator=g)),
                         {}),
    "matmul": lambda g: (torch.matmul, (torch.randn(3, 6, 50, generator=g), torch.randn(50, 4, generator=g)), {}),
}


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_emulated_bf16_op_is_the_float64_op_on_bf16_operands_rounded_to_bf16(layer, monkeypatch):
    """A bfloat16 kernel multiplies bfloat16 operands exactly and sums in float32: the exact result
    rounded to bfloat16, give or take one step where the float32 sum lands near a rounding tie."""
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "fp32-emulated")
    op, args, kwargs = LAYERS[layer](torch.Generator().manual_seed(3))
    with precision.autocast("cpu", "bf16"):
        out = op(*args, **kwargs)
    exact = op(*(_bf16(a) for a in args), **kwargs).to(torch.bfloat16)
    assert out.dtype == torch.bfloat16
    apart = _ulps_apart(out, exact)
    assert apart.max() <= 1 and (apart == 0).float().mean() > 0.99
    with torch.autocast("cpu", enabled=False):  # autocast off inside the context: the op as it is
        with precision.autocast("cpu", "bf16"), torch.autocast("cpu", enabled=False):
            plain = op(*args, **kwargs)
    assert plain.dtype == torch.float32 and torch.equal(plain, op(*args, **kwargs))


def test_emulated_bf16_convolution_backward_rounds_the_exact_gradients_once(monkeypatch):
    """Backward too: the input and weight gradients are the float64 gradients of the bf16-rounded
    operands and output gradient, rounded to bfloat16 (the weight's then held in float32)."""
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "fp32-emulated")
    g = torch.Generator().manual_seed(0)
    conv = nn.Conv2d(6, 8, 3, padding=1, groups=2)
    x = torch.rand(2, 6, 10, 10, generator=g).requires_grad_()
    grad_out = torch.randn(2, 8, 10, 10, generator=g).to(torch.bfloat16)
    with precision.autocast("cpu", "bf16"):
        y = conv(x)
    y.backward(grad_out)
    x64, w64 = _bf16(x.detach()).requires_grad_(), _bf16(conv.weight.detach()).requires_grad_()
    torch.nn.functional.conv2d(x64, w64, _bf16(conv.bias.detach()), padding=1, groups=2).backward(grad_out.double())
    assert x.grad.dtype == conv.weight.grad.dtype == torch.float32  # float32 leaves, bf16 values
    for emulated, exact in ((x.grad, x64.grad), (conv.weight.grad, w64.grad)):
        apart = _ulps_apart(emulated, exact.to(torch.bfloat16))
        assert apart.max() <= 1 and (apart == 0).float().mean() > 0.99


def test_emulated_bf16_model_is_nearer_native_bf16_than_fp32_is(monkeypatch):
    """Same rounding points: the emulation departs from native bf16 far less than fp32 does."""
    torch.manual_seed(0)
    model = build_model("A1", widths=(4, 4, 4, 8, 8)).eval()
    x = _inputs(batch=1, size=32)
    outputs = {}
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        outputs["fp32"] = model(x)
        for kernels in precision.BF16_KERNELS:
            monkeypatch.setenv(precision.BF16_KERNELS_ENV, kernels)
            with precision.autocast("cpu", "bf16"):
                outputs[kernels] = {k: v.float() for k, v in model(x).items()}
    for task in ("seg", "depth"):
        emulated = (outputs["fp32-emulated"][task] - outputs["native"][task]).abs().max()
        fp32 = (outputs["fp32"][task] - outputs["native"][task]).abs().max()
        assert emulated < 0.25 * fp32, task


def test_bf16_kernels_are_native_on_fast_hardware_emulated_without_and_the_environment_decides(monkeypatch):
    monkeypatch.delenv(precision.BF16_KERNELS_ENV, raising=False)
    monkeypatch.setattr(precision, "has_fast_bf16", lambda device="cpu": False)
    assert precision.bf16_kernels("cpu") == "fp32-emulated"
    monkeypatch.setattr(precision, "has_fast_bf16", lambda device="cpu": True)
    assert precision.bf16_kernels("cpu") == "native"
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "fp32-emulated")
    assert precision.bf16_kernels("cpu") == "fp32-emulated"
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "onednn")
    with pytest.raises(ValueError, match=r"RGBDVS_BF16_KERNELS must be 'auto' or one of .*native.*got 'onednn'"):
        precision.autocast("cpu", "bf16")
    monkeypatch.setenv(precision.BF16_KERNELS_ENV, "fp32-emulated")
    with pytest.raises(ValueError, match="for the CPU"):
        precision.autocast("cuda", "bf16")
    with pytest.raises(ValueError, match=r"kernels must be one of \('native', 'fp32-emulated'\) or None, got 'amx'"):
        precision.autocast("cpu", "bf16", kernels="amx")
    monkeypatch.setattr(precision, "has_fast_bf16", lambda device="cpu": False)
    monkeypatch.delenv(precision.BF16_KERNELS_ENV)
    monkeypatch.setattr(precision, "_warned", set())
    with _no_warning():  # the emulation is fast: no warning
        with precision.autocast("cpu", "bf16"):
            pass


def test_emulated_bf16_leaves_float64_ops_alone_as_autocast_does():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(1, 3, 8, 8, generator=g, dtype=torch.float64)
    w = torch.randn(4, 3, 3, 3, generator=g, dtype=torch.float64)
    with precision.autocast("cpu", "bf16", kernels="fp32-emulated"):
        inside = torch.nn.functional.conv2d(x, w, padding=1)
    assert inside.dtype == torch.float64 and torch.equal(inside, torch.nn.functional.conv2d(x, w, padding=1))
