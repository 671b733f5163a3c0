"""The structure of the paper's Fig. 2, read from a ``MultiViewNet`` and drawn as a block diagram.

``describe(model)`` walks the model's named modules and returns what Fig. 2 shows: the views,
modalities and tasks, every grouped layer with its groups and per-group channels, and the
fusion points: the cross-view concatenation (each modality's V level-2 maps into its view-fusion
bottleneck), the cross-modality one (the bottlenecks into the neck), and the concatenations
into the task bottlenecks and decoders (upsampled map + every modality's skip). Each fusion's
input channels are checked against the sum of what feeds it, so a model whose wiring no longer
matches raises instead of being drawn wrongly. ``draw(structure)`` lays it out with matplotlib.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from matplotlib.figure import Figure
from matplotlib.patches import FancyBboxPatch
from torch import nn

from rgbdvs.constants import MODALITY_CHANNELS, TASK_CHANNELS, VIEW_LETTER, VIEWS

__all__ = ["Layer", "Structure", "describe", "draw", "COLOURS"]

COLOURS = {"rgb": "#f6b3b3", "dvs": "#b3cdf6", "depth": "#c6e5b0", "seg": "#f1dca7", "fusion": "#dcdcdc"}


@dataclass(frozen=True)
class Layer:
    """One block of the model: ``channels`` per group, input first (a ConvBlock's channel list,
    or (in, out) of a 1×1 head); ``sources`` the (what, channels) concatenated into it."""

    name: str  # module path in the model, e.g. "encoders.dvs.2"
    role: str  # encoder, view_fusion, neck, task_fusion, decoder, head
    groups: int
    channels: tuple[int, ...]
    modality: str | None = None
    task: str | None = None
    level: int | None = None
    sources: tuple[tuple[str, int], ...] = ()

    @property
    def is_fusion(self) -> bool:
        return len(self.sources) > 1

    @property
    def label(self) -> str:
        """What the diagram writes on the block: the concatenation, then the channel chain."""
        chain = "→".join(str(c) for c in self.channels)
        if not self.is_fusion:
            return chain
        counts = [c for _, c in self.sources]
        cat = f"{len(counts)}×{counts[0]}" if len(set(counts)) == 1 else "+".join(map(str, counts))
        return f"cat {cat}\n{chain}"


@dataclass(frozen=True)
class Structure:
    views: tuple[str, ...]
    modalities: tuple[str, ...]
    tasks: tuple[str, ...]
    layers: tuple[Layer, ...] = field(default_factory=tuple)

    def layer(self, name: str) -> Layer:
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise KeyError(f"no layer {name!r}; layers: {', '.join(l.name for l in self.layers)}")

    def fusions(self) -> list[Layer]:
        return [layer for layer in self.layers if layer.is_fusion]


def _block_channels(module: nn.Module, name: str) -> tuple[int, tuple[int, ...]]:
    """(groups, per-group channel chain) of a ConvBlock (its convs) or a Conv2d head."""
    convs = [m for m in module.modules() if isinstance(m, nn.Conv2d)]
    if not convs:
        raise ValueError(f"describe: module {name!r} ({type(module).__name__}) holds no Conv2d")
    groups = convs[0].groups
    chain = (convs[0].in_channels // groups, *(c.out_channels // groups for c in convs))
    return groups, chain


def _check_sum(layer: Layer) -> Layer:
    if layer.sources and sum(c for _, c in layer.sources) != layer.channels[0]:
        raise ValueError(f"describe: {layer.name} takes {layer.channels[0]} channels per group, but what "
                         f"feeds it sums to {sum(c for _, c in layer.sources)}: {list(layer.sources)}")
    return layer


def describe(model: nn.Module) -> Structure:
    """The Fig. 2 structure of a ``MultiViewNet`` (A0, A1 or any modalities/widths/views)."""
    needed = ("encoders", "view_fusion", "neck", "task_fusion", "decoder", "heads")
    missing = [n for n in needed if not hasattr(model, n)]
    if missing:
        raise TypeError(f"describe: {type(model).__name__} is not a MultiViewNet (lacks {missing})")
    modules = dict(model.named_modules())
    modalities, tasks = tuple(model.encoders.keys()), tuple(model.task_fusion.keys())
    views_n = model.encoders[modalities[0]][0][0].groups
    views = tuple(VIEWS[:views_n]) if views_n <= len(VIEWS) else tuple(f"view{i}" for i in range(views_n))
    layers: list[Layer] = []

    def add(name: str, role: str, **kw) -> Layer:
        groups, chain = _block_channels(modules[name], name)
        layers.append(_check_sum(Layer(name, role, groups, chain, **kw)))
        return layers[-1]

    enc = {}
    for m in modalities:
        for level in range(len(model.encoders[m])):
            enc[m, level] = add(f"encoders.{m}.{level}", "encoder", modality=m, level=level,
                                sources=((f"{m} input", MODALITY_CHANNELS.get(m, 0)),) if level == 0 else ())
    top = len(model.encoders[modalities[0]]) - 1
    fused = {m: add(f"view_fusion.{m}", "view_fusion", modality=m,
                    sources=tuple((f"encoders.{m}.{top}/{v}", enc[m, top].channels[-1]) for v in views))
             for m in modalities}
    neck = add("neck", "neck", sources=tuple((f"view_fusion.{m}", fused[m].channels[-1]) for m in modalities))
    tfused = {t: add(f"task_fusion.{t}", "task_fusion", task=t,
                     sources=(("neck", neck.channels[-1]),
                              *((f"view_fusion.{m}", fused[m].channels[-1]) for m in modalities)))
              for t in tasks}
    up = tfused[tasks[0]].channels[-1]
    for i in range(len(model.decoder)):
        level = top - i
        layer = add(f"decoder.{i}", "decoder", level=level,
                    sources=(("up", up), *((f"encoders.{m}.{level}", enc[m, level].channels[-1]) for m in modalities)))
        up = layer.channels[-1]
    for t in tasks:
        head = add(f"heads.{t}", "head", task=t, sources=(("decoder", up),))
        if head.channels[-1] != TASK_CHANNELS.get(t, head.channels[-1]):
            raise ValueError(f"describe: head {t} gives {head.channels[-1]} channels, expected {TASK_CHANNELS[t]}")
    return Structure(views=views, modalities=modalities, tasks=tasks, layers=tuple(layers))


# --- drawing --------------------------------------------------------------------------------

_BOX_W, _BOX_H = 0.8, 0.62
# x of each column: inputs, 3 encoder levels, view fusion, neck, task fusion, 3 decoder levels, heads.
_X = {"input": 0.0, "encoder": 1.1, "view_fusion": 4.7, "neck": 6.0, "task_fusion": 7.3, "decoder": 8.7,
      "head": 12.25, "output": 13.35}


def _box(ax, x, y, text, colour, *, gid, height=_BOX_H, width=_BOX_W, fontsize=6.5):
    ax.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.02",
                                facecolor=colour, edgecolor="black", lw=0.6, gid=gid))
    ax.text(x, y, text, ha="center", va="center", fontsize=fontsize, gid=gid)


def _line(ax, a, b, *, dashed=False, alpha=0.8):
    ax.plot([a[0], b[0]], [a[1], b[1]], ls="--" if dashed else "-", lw=0.5 if dashed else 0.7,
            color="grey" if dashed else "black", alpha=alpha, zorder=0)


def _group_frame(ax, x, ys, layer: Layer):
    """A frame around the boxes one grouped conv computes, labelled with its groups."""
    lo, hi = min(ys) - _BOX_H / 2 - 0.08, max(ys) + _BOX_H / 2 + 0.08
    ax.add_patch(FancyBboxPatch((x - _BOX_W / 2 - 0.08, lo), _BOX_W + 0.16, hi - lo, boxstyle="round,pad=0.02",
                                facecolor="none", edgecolor="dimgrey", lw=0.6, ls=":", gid=f"group:{layer.name}"))
    ax.text(x, hi + 0.05, f"g={layer.groups}", ha="center", va="bottom", fontsize=5.5, color="dimgrey")


def draw(structure: Structure, *, title: str = "") -> Figure:
    """Fig. 2 as a block diagram: one row per (modality, view) on the encoder side and per
    (task, view) on the decoder side; dotted frames are grouped convs (``g`` = groups); the
    grey boxes are the fusion points; dashed lines the skip connections. Every box's text is
    its layer's ``label`` (per-group channels) and its gid the layer name (``/view`` per view)."""
    views, mods, tasks = structure.views, structure.modalities, structure.tasks
    V, rows = len(views), max(len(mods), len(tasks)) * len(views)
    fig = Figure(figsize=(12.5, 0.55 * rows + 1.6))
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.9 if title else 0.97))
    ax.set_xlim(-0.6, 13.9)
    ax.set_ylim(-0.8, rows + 0.2)
    ax.axis("off")

    def y_of(block: int, v: int, blocks: int) -> float:  # rows centred when one side has fewer
        return rows - 0.5 - (block * V + v) - (rows - blocks * V) / 2

    enc_y = {(m, v): y_of(i, v, len(mods)) for i, m in enumerate(mods) for v in range(V)}
    dec_y = {(t, v): y_of(i, v, len(tasks)) for i, t in enumerate(tasks) for v in range(V)}
    centre = lambda ys: sum(ys) / len(ys)  # noqa: E731
    encoders = [l for l in structure.layers if l.role == "encoder"]
    for (m, v), y in enc_y.items():
        _box(ax, _X["input"], y, f"{m} {VIEW_LETTER.get(views[v], views[v])}\n{MODALITY_CHANNELS.get(m, '')}",
             COLOURS.get(m, "white"), gid=f"input:{m}/{views[v]}")
    for layer in encoders:
        x = _X["encoder"] + 1.2 * layer.level
        for v in range(V):
            y = enc_y[layer.modality, v]
            _box(ax, x, y, layer.label, COLOURS.get(layer.modality, "white"), gid=f"{layer.name}/{views[v]}")
            _line(ax, (x - 1.2 + _BOX_W / 2 if layer.level else _X["input"] + _BOX_W / 2, y), (x - _BOX_W / 2, y))
        _group_frame(ax, x, [enc_y[layer.modality, v] for v in range(V)], layer)
    last_enc_x = _X["encoder"] + 1.2 * max(l.level for l in encoders)
    fused_at = {}
    for m in mods:
        layer = structure.layer(f"view_fusion.{m}")
        y = centre([enc_y[m, v] for v in range(V)])
        _box(ax, _X["view_fusion"], y, layer.label, COLOURS["fusion"], gid=layer.name, height=1.0, width=1.1)
        for v in range(V):  # the cross-view concatenation
            _line(ax, (last_enc_x + _BOX_W / 2, enc_y[m, v]), (_X["view_fusion"] - 0.55, y))
        fused_at[m] = y
    neck = structure.layer("neck")
    y_neck = centre(list(fused_at.values()))
    _box(ax, _X["neck"], y_neck, neck.label, COLOURS["fusion"], gid="neck", height=1.0, width=1.1)
    for m, y in fused_at.items():  # the cross-modality concatenation
        _line(ax, (_X["view_fusion"] + 0.55, y), (_X["neck"] - 0.55, y_neck))
    _draw_decoders(ax, structure, dec_y, enc_y, fused_at, y_neck, last_enc_x)
    ax.text(-0.5, -0.55, "channels are per group (per view or per task·view); g = groups of the grouped conv; "
            "grey = fusion (concatenation); dashed = skip connections", fontsize=6.5, color="dimgrey")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def _draw_decoders(ax, structure: Structure, dec_y, enc_y, fused_at, y_neck, last_enc_x) -> None:
    views, V = structure.views, len(structure.views)
    for t in structure.tasks:
        layer = structure.layer(f"task_fusion.{t}")
        y = sum(dec_y[t, v] for v in range(V)) / V
        _box(ax, _X["task_fusion"], y, layer.label, COLOURS["fusion"], gid=layer.name, height=1.0, width=1.1)
        _line(ax, (_X["neck"] + 0.55, y_neck), (_X["task_fusion"] - 0.55, y))
        for fy in fused_at.values():  # every modality's bottleneck map joins the task bottleneck
            _line(ax, (_X["view_fusion"] + 0.55, fy), (_X["task_fusion"] - 0.55, y), dashed=True)
        for v in range(V):
            _line(ax, (_X["task_fusion"] + 0.55, y), (_X["decoder"] - _BOX_W / 2, dec_y[t, v]))
    decoders = [l for l in structure.layers if l.role == "decoder"]
    top = max(l.level for l in decoders)
    for i, layer in enumerate(decoders):
        x = _X["decoder"] + 1.2 * i
        enc_x = _X["encoder"] + 1.2 * layer.level
        for t in structure.tasks:
            for v in range(V):
                y = dec_y[t, v]
                _box(ax, x, y, layer.label, COLOURS.get(t, "white"), gid=f"{layer.name}/{t}/{views[v]}")
                if i:
                    _line(ax, (x - 1.2 + _BOX_W / 2, y), (x - _BOX_W / 2, y))
                for m in structure.modalities:  # this view's skip from every modality
                    _line(ax, (enc_x, enc_y[m, v] - _BOX_H / 2), (x, y + _BOX_H / 2), dashed=True, alpha=0.25)
        _group_frame(ax, x, [dec_y[t, v] for t in structure.tasks for v in range(V)], layer)
    for t in structure.tasks:
        head = structure.layer(f"heads.{t}")
        for v in range(V):
            y = dec_y[t, v]
            _box(ax, _X["head"], y, head.label, COLOURS.get(t, "white"), gid=f"{head.name}/{views[v]}")
            _line(ax, (_X["decoder"] + 1.2 * top + _BOX_W / 2, y), (_X["head"] - _BOX_W / 2, y))
            _box(ax, _X["output"], y, f"{t} {VIEW_LETTER.get(views[v], views[v])}", COLOURS.get(t, "white"),
                 gid=f"output:{t}/{views[v]}")
            _line(ax, (_X["head"] + _BOX_W / 2, y), (_X["output"] - _BOX_W / 2, y))
