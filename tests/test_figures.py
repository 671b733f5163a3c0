"""rgbdvs.analysis.figures (display and image grids) and rgbdvs.analysis.diagram (Fig. 2 read from the model)."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.patches import FancyBboxPatch
from matplotlib.text import Text

from rgbdvs.analysis import diagram, figures
from rgbdvs.constants import VIEWS
from rgbdvs.encoding import PALETTE
from rgbdvs.models import MultiViewNet, build_model
from rgbdvs.models.blocks import ConvBlock


def _gids(figure) -> set[str]:
    return {p.get_gid() for p in figure.findobj(FancyBboxPatch) if p.get_gid()}


def _texts(figure) -> dict[str, str]:
    return {t.get_gid(): t.get_text() for t in figure.findobj(Text) if t.get_gid()}


# --- diagram -----------------------------------------------------------------------------------


def test_a0_has_no_dvs_branch_and_a1_has_one():
    a0, a1 = diagram.describe(build_model("A0")), diagram.describe(build_model("A1"))
    assert a0.modalities == ("rgb",) and a1.modalities == ("rgb", "dvs")
    assert not any("dvs" in g for g in _gids(diagram.draw(a0)))
    drawn = _gids(diagram.draw(a1))
    assert {f"encoders.dvs.{level}/{view}" for level in range(3) for view in VIEWS} <= drawn
    assert "view_fusion.dvs" in drawn
    # the cross-modality concatenation: the neck takes one bottleneck map per modality
    assert [s for s, _ in a1.layer("neck").sources] == ["view_fusion.rgb", "view_fusion.dvs"]
    assert [s for s, _ in a0.layer("neck").sources] == ["view_fusion.rgb"]


def test_channels_and_groups_are_the_models():
    model = build_model("A1")
    structure = diagram.describe(model)
    for layer in structure.layers:
        module = dict(model.named_modules())[layer.name]
        if isinstance(module, ConvBlock):
            assert layer.channels == module.channels and layer.groups == module.groups
    w0, w1, w2, w3, w4 = model.widths
    # hand-worked from Fig. 2: 4 views × w2 into each view fusion; neck + 2 bottlenecks per task
    assert structure.layer("view_fusion.rgb").channels[0] == 4 * w2
    assert structure.layer("task_fusion.seg").channels[0] == w4 + 2 * w3
    assert structure.layer("decoder.2").groups == 2 * 4  # tasks × views
    assert structure.layer("heads.seg").channels == (w0, 6)


def test_a_change_in_the_model_changes_the_drawing():
    model = MultiViewNet(modalities=("rgb", "dvs"), widths=(4, 6, 10, 14, 20), num_views=2)
    structure = diagram.describe(model)
    assert structure.views == VIEWS[:2]
    figure = diagram.draw(structure)
    texts = _texts(figure)
    assert texts["view_fusion.dvs"] == "cat 2×10\n20→14→14→14"
    assert texts["neck"] == "cat 2×14\n28→20→20→20"
    assert texts["encoders.dvs.0/left"] == "2→4→4"
    encoder_boxes = [g for g in _gids(figure) if g.startswith("encoders.rgb.0/")]
    assert sorted(encoder_boxes) == ["encoders.rgb.0/front", "encoders.rgb.0/left"]


def test_a_fusion_whose_inputs_do_not_add_up_raises():
    model = build_model("A1")
    model.neck = ConvBlock([100, 128, 128, 128])  # 100 in, where its inputs give 2 × 64
    with pytest.raises(ValueError, match="neck takes 100 channels"):
        diagram.describe(model)
    with pytest.raises(TypeError, match="not a MultiViewNet"):
        diagram.describe(build_model("W-Net", width=0.125))


# --- figures -----------------------------------------------------------------------------------


def test_as_image_converts_the_package_encodings():
    dvs = np.zeros((2, 2, 3), np.uint8)
    dvs[0, 0, 0] = 255  # positive → blue
    dvs[1, 1, 2] = 255  # negative → red
    image = figures.as_image(dvs)
    assert image.shape == (2, 3, 3)
    assert image[0, 0].tolist() == [0, 0, 1] and image[1, 2].tolist() == [1, 0, 0] and image[0, 1].sum() == 0
    mask = np.zeros((6, 2, 2), np.uint8)
    mask[1] = 1  # road
    assert figures.as_image(mask).reshape(-1, 3).tolist() == [list(PALETTE["road"])] * 4
    chw = np.arange(12, dtype=np.float32).reshape(3, 2, 2)
    assert np.array_equal(figures.as_image(chw)[1, 0], chw[:, 1, 0])
    with pytest.raises(ValueError, match=r"shape \(4, 5, 5\)"):
        figures.as_image(np.zeros((4, 5, 5)))


def test_view_grid_has_one_panel_per_row_and_view():
    rgb = np.zeros((4, 8, 8, 3), np.uint8)
    dvs = np.zeros((4, 2, 8, 8), np.uint8)
    figure = figures.view_grid([("RGB", rgb), ("DVS", dvs), ("depth", np.zeros((4, 8, 8), np.uint8))])
    assert len(figure.axes) == 3 * 4
    assert [ax.get_title() for ax in figure.axes[:4]] == list(VIEWS)
    assert figure.axes[4].get_ylabel() == "DVS"
    with pytest.raises(ValueError, match="row 'DVS' has 3 images for 4 columns"):
        figures.view_grid([("DVS", dvs[:3])])


def test_show_returns_png_bytes_of_the_figure(tmp_path):
    figure = figures.image_grid([("a", [np.ones((4, 4))])], columns=["x"])
    shown = figures.show(figure)
    assert shown.data[:8] == b"\x89PNG\r\n\x1a\n" and shown.format == "png"
    assert figures.show(figure, dpi=120).data != shown.data  # rendered here, at the dpi asked
    path = tmp_path / "f.png"
    path.write_bytes(shown.data)
    assert figures.show(path).data == shown.data
    with pytest.raises(TypeError, match="got int"):
        figures.show(3)


# --- figure 4 from the committed converged scale -----------------------------------------------

CONVERGED = Path(__file__).resolve().parents[1] / "results" / "converged"


def test_figure4_from_committed_weights_redraws_the_committed_figure():
    # The picked samples regenerated and the float16 weights back in float32 give the PNG the
    # figure4 rule saved, but for pixels that rounding can flip: the committed W-Net rows were drawn
    # from its full float32 weights, on the machine that trained it (0.5 % of the pixels differ there).
    figure = figures.figure4_from_committed(CONVERGED)
    assert figures.differing_pixels(figure, CONVERGED / "figure4.png") < 0.01


def test_figure4_from_committed_names_what_is_missing_or_does_not_match(tmp_path):
    import json

    results = tmp_path / "converged"
    results.mkdir()
    with pytest.raises(FileNotFoundError, match="figure4_samples.json is missing"):
        figures.figure4_from_committed(results)
    picked = json.loads((CONVERGED / "figure4_samples.json").read_text())
    (results / "figure4_samples.json").write_text(json.dumps(picked))
    with pytest.raises(FileNotFoundError, match="no paper model .* has committed weights for set"):
        figures.figure4_from_committed(results)
    (results / "runs").symlink_to(CONVERGED / "runs", target_is_directory=True)
    first = next(iter(picked.values()))
    first["index"] += 1  # another scene than the one whose meta was recorded
    (results / "figure4_samples.json").write_text(json.dumps(picked))
    with pytest.raises(ValueError, match=r"does not regenerate as .*'index': \(0, 1\)"):
        figures.figure4_from_committed(results)


def test_differing_pixels_counts_changed_pixels_and_a_size_change_as_all(tmp_path):
    from matplotlib.figure import Figure

    def line(ys, width=2.0):
        figure = Figure(figsize=(width, 1.0))
        figure.subplots().plot([0, 1], ys)
        return figure

    figures.save_png(line([1, 0]), tmp_path / "saved.png")
    assert figures.differing_pixels(line([1, 0]), tmp_path / "saved.png") == 0.0
    assert 0.0 < figures.differing_pixels(line([0, 1]), tmp_path / "saved.png") < 0.5  # the other diagonal
    assert figures.differing_pixels(line([1, 0], width=3.0), tmp_path / "saved.png") == 1.0
    with pytest.raises(FileNotFoundError, match="cannot read .*absent.png"):
        figures.differing_pixels(line([1, 0]), tmp_path / "absent.png")
