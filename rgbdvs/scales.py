"""Named experiment scales: how much data, how many epochs and seeds a reproduction uses.

``paper`` is the paper's setting (4000/1000/1000 samples per set at 128 px, early stopping
only, for a GPU); ``medium`` and ``ci`` shrink it so that it runs on a few CPU cores;
``converged`` trains to the paper's stopping rule on 2 CPU cores (planned with
:func:`plan_budget`). Pick one by name, or through the environment variable ``RGBDVS_SCALE``.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from typing import Mapping, Sequence

from rgbdvs.constants import ARMS, CLASSMEAN_ARMS, WNET_ARMS, WNET_RECIPE_ARMS

ENV_VAR = "RGBDVS_SCALE"
DEFAULT_SCALE = "ci"


SET_MARKER = "reproduce_key.json"  # in a generated set's folder: the key (committed.data_key) it is of


def written_key(root) -> dict | None:
    """The key (``committed.data_key``) of the generated set in folder ``root``, from its marker;
    None where the folder holds none (not a set ``Scale.write_set`` wrote, or an unreadable marker)."""
    import json
    from pathlib import Path

    try:
        key = json.loads((Path(root) / SET_MARKER).read_text())
    except (OSError, ValueError):
        return None
    return key if isinstance(key, dict) else None


# The fields that say which runs a scale has, not how any one of them trains or is scored.
SEED_FIELDS = ("seeds", "wnet_seeds", "classmean_seeds", "wnet_sgd_seeds")


@dataclass(frozen=True)
class Scale:
    name: str
    image_size: int
    sizes: dict[str, int]  # samples per split of each set: {"train", "val", "test"}
    max_epochs: int | None  # A0/A1 cap; None = train until early stopping (the paper)
    seeds: tuple[int, ...]  # A0/A1 training seeds
    wnet_width: float  # channel multiplier of the W-Net stand-in (1.0 = the W-Net paper's)
    wnet_max_epochs: int | None
    wnet_batch_size: int = 2  # the W-Net paper's batch size
    wnet_seeds: tuple[int, ...] = (0,)  # W-Net is the expensive one: one seed unless asked
    wnet_precision: str | None = None  # W-Net's training and test precision; None = the plan's
    precision: str | None = None  # every other run's training and test precision; None = the plan's
    batch_size: int = 16  # A0/A1, the paper's
    eval_samples: int | None = None  # test samples evaluated (None = the whole test split)
    fps_warmup: int = 5
    fps_repeats: int = 30
    workers: int = 0  # DataLoader workers (0: load in the training process; best on 2 cores)
    data_workers: int | None = None  # data-generation processes (None: all cores)
    data_seed: int = 0
    # The generator's DVS model (rgbdvs.synthetic.carla_dvs): "linear" (ci, medium: their
    # committed data and results) or "carla" (events from the 8-bit frames, as CARLA's camera).
    dvs_source: str = "linear"
    # Seeds of the extra A0 and A1 arms trained with the class-mean Dice ("paper_classmean"); () = none.
    # A dict gives each "<set>/<arm>" its own seeds (the arms whose seeds are landing one by one).
    classmean_seeds: tuple[int, ...] | dict[str, tuple[int, ...]] = ()
    # Seeds of the W-Net arms trained by A0/A1's recipe (constants.WNET_RECIPE_ARMS: "W-Net-sgd",
    # "W-Net-sgd-zerohead"), at wnet_width and wnet_precision, to the paper's stopping rule capped at
    # wnet_sgd_max_epochs; () = none; a dict: per "<set>/<arm>", as classmean_seeds.
    wnet_sgd_seeds: tuple[int, ...] | dict[str, tuple[int, ...]] = ()
    wnet_sgd_max_epochs: int | None = None
    # Samples of the degradation sweep test set per set (rgbdvs.synthetic.sweep; the workflow's sweep
    # rules score every A0/A1 run on it); 0 = no sweep.
    sweep_samples: int = 0
    # Generator settings of the scale's own data (rgbdvs.synthetic.degradation.Degradation fields, e.g.
    # {"night_light": 0.1} to train on darker nights); {} = today's. In the data key when not empty.
    degradation: dict = field(default_factory=dict)
    # The scale whose runs of the same models and seeds this one's are set against, scene by scene
    # on their shared sweep set (the dark_pair rule; the dark scales: "converged"); None = none.
    baseline: str | None = None
    sets: tuple[str, ...] = ("A", "B")  # the sets it trains on (rgbdvs.splits.SETS)

    def __post_init__(self) -> None:
        missing = {"train", "val", "test"} - set(self.sizes)
        if missing:
            raise ValueError(f"Scale {self.name!r}: sizes lacks splits {sorted(missing)}")
        if self.dvs_source not in ("carla", "linear"):  # carla_dvs.DVS_SOURCES, without importing the renderer
            raise ValueError(f"Scale {self.name!r}: dvs_source must be 'carla' or 'linear', got {self.dvs_source!r}")
        for name in ("wnet_precision", "precision"):
            if getattr(self, name) not in (None, "fp32", "bf16"):  # rgbdvs.precision.PRECISIONS, or the plan's
                raise ValueError(f"Scale {self.name!r}: {name} must be None, 'fp32' or 'bf16', got {getattr(self, name)!r}")
        if "dvs_source" in self.degradation:
            raise ValueError(f"Scale {self.name!r}: give the DVS source as Scale.dvs_source, not in degradation")
        self.generator_settings()  # validates the fields and values, naming the bad one

    def precision_of(self, model: str, precision: str) -> str:
        """The precision ``model`` trains and is tested in when the plan's is ``precision``."""
        if model in WNET_ARMS and self.wnet_precision:
            return self.wnet_precision
        return self.precision or precision

    def seeds_of(self, set_name: str, model: str) -> tuple[int, ...]:
        """The seeds of ``model`` trained on set ``set_name``."""
        per_set = {**dict.fromkeys(CLASSMEAN_ARMS, self.classmean_seeds),
                   **dict.fromkeys(WNET_RECIPE_ARMS, self.wnet_sgd_seeds)}
        if model in per_set:  # a tuple for every set, or a dict by "<set>/<arm>"
            seeds = per_set[model]
            return tuple(seeds.get(f"{set_name}/{model}", ()) if isinstance(seeds, dict) else seeds)
        return tuple(self.wnet_seeds if model == "W-Net" else self.seeds)

    def planned_runs(self, sets: Sequence[str] | None = None, seeds: Mapping[str, Sequence[int]] | None = None) -> list:
        """The runs (``RunTag``) of this scale on ``sets`` (default: its own), in the order its tables list
        them: sets, models (ARMS), seeds. ``seeds`` replaces an arm's seeds, by "<set>/<arm>" or "<arm>"
        (the workflow's ``--config seeds``)."""
        from rgbdvs.runs import RunTag

        seeds = seeds or {}
        return [RunTag(s, m, int(seed)) for s in (self.sets if sets is None else sets) for m in ARMS
                for seed in seeds.get(f"{s}/{m}", seeds.get(m, self.seeds_of(s, m)))]

    def trains_classmean(self) -> bool:
        """Whether any class-mean arm has a seed on any set."""
        seeds = self.classmean_seeds
        return any(seeds.values()) if isinstance(seeds, dict) else bool(seeds)

    def train_config(self, model: str, seed: int, *, precision: str = "fp32", device: str = "cpu"):
        """The ``TrainConfig`` of one run of this scale: the one definition that the workflow's
        training, the committed-run key and ``python -m rgbdvs train`` share. ``precision``: the
        one asked for; the scale's own (``precision_of``) wins."""
        from rgbdvs.train import TrainConfig

        common = dict(seed=seed, device=device, num_workers=self.workers, precision=self.precision_of(model, precision))
        if model == "W-Net":
            return TrainConfig.for_wnet(model_options={"width": self.wnet_width}, batch_size=self.wnet_batch_size,
                                        max_epochs=self.wnet_max_epochs, **common)
        if model in WNET_RECIPE_ARMS:
            return TrainConfig.for_wnet(WNET_RECIPE_ARMS[model], model_options={"width": self.wnet_width},
                                        batch_size=self.batch_size, max_epochs=self.wnet_sgd_max_epochs, **common)
        if model in CLASSMEAN_ARMS:
            return TrainConfig(model=CLASSMEAN_ARMS[model], loss="paper_classmean", batch_size=self.batch_size,
                               max_epochs=self.max_epochs, **common)
        return TrainConfig(model=model, batch_size=self.batch_size, max_epochs=self.max_epochs, **common)

    def write_set(self, set_name: str, root, *, progress: bool = False) -> dict:
        """Generate this scale's set ``set_name`` under ``root`` with ``data.write_dataset``
        (resumable: verified samples are kept) and return its key (``committed.data_key``); a set
        of another configuration there is replaced. The key is kept in ``root/SET_MARKER``."""
        import json
        import shutil
        from pathlib import Path

        from rgbdvs.committed import data_key
        from rgbdvs.data import journal_path, write_dataset
        from rgbdvs.fileio import write_text

        root, key = Path(root), data_key(self, set_name)
        marker = root / SET_MARKER
        if root.exists() and written_key(root) != key:
            shutil.rmtree(root, ignore_errors=True)
            journal_path(root).unlink(missing_ok=True)
        root.mkdir(parents=True, exist_ok=True)
        write_text(marker, json.dumps(key, sort_keys=True))  # before the samples: it names what they are of
        write_dataset(root, set_name, sizes=dict(self.sizes), seed=self.data_seed, image_size=self.image_size,
                      workers=self.data_workers, progress=progress,
                      **({"dvs_source": self.dvs_source} if "dvs_source" in key else {}),
                      **({"degradation": self.generator_settings()} if "degradation" in key else {}))
        return key

    def generator_settings(self):
        """The scale's ``Degradation`` (today's generator where ``degradation`` is empty)."""
        from dataclasses import fields

        from rgbdvs.synthetic.degradation import Degradation

        unknown = sorted(set(self.degradation) - {f.name for f in fields(Degradation)})
        if unknown:
            raise ValueError(f"Scale {self.name!r}: unknown generator setting(s) {unknown} in degradation; "
                             f"valid: {', '.join(f.name for f in fields(Degradation) if f.name != 'dvs_source')}")
        return Degradation(dvs_source=self.dvs_source, **self.degradation)

    def to_dict(self) -> dict:
        return asdict(self)

    def settings_hash(self) -> str:
        """sha256 (16 hex digits) of every setting but the seed lists (``SEED_FIELDS``): what of the
        scale one run's jobs depend on beyond the run's key, so that a seed that joins changes
        no other run's record."""
        from rgbdvs.committed import key_hash

        return key_hash({k: v for k, v in self.to_dict().items() if k not in SEED_FIELDS})


SCALES: dict[str, Scale] = {
    # A few minutes on 2 CPU cores, data generation included: a smoke test of the pipeline.
    "ci": Scale(
        name="ci",
        image_size=64,
        sizes={"train": 48, "val": 16, "test": 16},
        max_epochs=4,
        seeds=(0,),
        wnet_width=0.125,
        wnet_max_epochs=2,
        batch_size=16,
        fps_warmup=2,
        fps_repeats=5,
    ),
    # About two hours on 2 CPU cores (measured: REPORT.md): enough epochs and seeds to see
    # the A0/A1 ordering and its spread across seeds.
    "medium": Scale(
        name="medium",
        image_size=64,
        sizes={"train": 800, "val": 200, "test": 200},
        max_epochs=12,
        seeds=(0, 1, 2),
        wnet_width=0.125,
        wnet_max_epochs=6,
        fps_repeats=50,
    ),
    # Trained to the paper's rule (plateau halving, patience 5, down to 1e-5; stop after 35
    # epochs without a better validation TM), capped at 200 epochs so that a best epoch near
    # 60-100 (the fitted convergence of medium's curves) stays out of the last 20 %.
    # 96 px: share of pole rows (runs of pole pixels in a mask row, generator masks of 15 test
    # samples per set) at least 2 px wide: 0.405 at 64 px, 0.506 at 96, 0.565 at 128 (median
    # 1, 2, 2 px); 128 px would cost 1.7x the training time (plan_budget) for +6 points.
    # Sizes from plan_budget for ~10 h of 2 cores at bf16 (see REPORT.md / the planning note).
    "converged": Scale(
        name="converged",
        image_size=96,
        sizes={"train": 400, "val": 100, "test": 200},
        max_epochs=200,
        seeds=(0, 1, 2, 3, 4),
        wnet_width=0.125,
        # W-Net at batch 2 costs ~2 min per epoch here (about 6x A1): to the paper's rule it would
        # take 3-7 h per run, so it is capped and labelled so (REPORT.md Section 3.3).
        wnet_max_epochs=30,
        # fp32 whatever the plan's: bf16 slows W-Net (batch 2) down on both CPUs measured, AMX
        # (medium scale: 110 s per epoch against 94 s) and AVX2 (96 px: 2.6 against 4.8 samples/s).
        wnet_precision="fp32",
        fps_repeats=50,
        dvs_source="carla",
        # the thin-object comparison (rgbdvs.analysis.thin_objects): seeds 0-3 of each arm are its design;
        # listed here are those trained, so that the workflow's target is what results/converged holds
        classmean_seeds={"A/A0-classmean": (0, 1, 2, 3), "A/A1-classmean": (0, 1, 2, 3),
                         "B/A0-classmean": (0, 1, 2, 3), "B/A1-classmean": (0, 1, 2, 3)},
        sweep_samples=1000,
        # W-Net by A0/A1's recipe (44 s per epoch at batch 16 in the recipe search, fp32): to the paper's
        # rule with a cap that keeps a best epoch near A0/A1's 40-180 out of the last 20 %
        wnet_sgd_max_epochs=300,
        wnet_sgd_seeds={"A/W-Net-sgd": (0,), "A/W-Net-sgd-zerohead": (0, 1), "B/W-Net-sgd-zerohead": (0, 1)},
    ),
    # The paper's setting, for a GPU.
    "paper": Scale(
        name="paper",
        image_size=128,
        sizes={"train": 4000, "val": 1000, "test": 1000},
        max_epochs=None,
        seeds=(0,),
        wnet_width=1.0,
        wnet_max_epochs=None,
        fps_warmup=20,
        fps_repeats=200,
        workers=8,
        dvs_source="carla",
    ),
}


def _trained_darker(night_light: float, label: str) -> Scale:
    """The converged scale's set A with darker nights (``Degradation.night_light``), A0 and A1 of
    seed 0 only: the sweep's models trained on a darkness level (REPORT.md Section 4.4). Its sweep test set is
    the converged scale's (same seed stream), so the gaps of both pair on the same scenes.
    fp32 whatever the plan's: bf16 is fast only with AMX / AVX512-BF16 (or a GPU), which not every
    machine has, and one precision for both runs keeps the pair comparable on any machine."""
    from dataclasses import replace

    return replace(SCALES["converged"], name=f"converged_night{label}", seeds=(0,), wnet_seeds=(),
                   classmean_seeds=(), wnet_sgd_seeds=(), degradation={"night_light": night_light}, precision="fp32",
                   baseline="converged", sets=("A",))


SCALES.update({s.name: s for s in (_trained_darker(1 / 3, "3"), _trained_darker(1 / 10, "10"))})


def get_scale(name: str | None = None) -> Scale:
    """The scale called ``name``, else the one named by $RGBDVS_SCALE, else ``ci``."""
    name = name or os.environ.get(ENV_VAR) or DEFAULT_SCALE
    if name not in SCALES:
        raise KeyError(f"unknown scale {name!r}; known scales: {', '.join(SCALES)}")
    return SCALES[name]


# --- planning ---------------------------------------------------------------------------------


def _runs_per_set(scale: Scale) -> dict[str, int]:
    per_set = {"A0 class-mean Dice": "A0-classmean", "A1 class-mean Dice": "A1-classmean",
               **{arm: arm for arm in WNET_RECIPE_ARMS}}
    return {"A0": len(scale.seeds), "A1": len(scale.seeds), "W-Net": len(scale.wnet_seeds),
            **{label: max(len(scale.seeds_of(s, arm)) for s in ("A", "B")) for label, arm in per_set.items()}}


def plan_budget(scale: Scale, samples_per_s_train: float, samples_per_s_eval: float, *,
                epochs: Sequence[int] | None = None, sets: int = 2,
                wnet_samples_per_s_train: float | None = None, verbose: bool = True) -> dict[str, float]:
    """Print and return the compute estimate of ``scale``: runs × epochs × samples / speed.

    Per epoch a run trains on the train split and validates on the val split; each run is then
    tested once. ``epochs``: the epoch counts to estimate at (default: the scale's caps, or
    (60, 100) where there is none); the estimate for the cap is the worst case. Speeds in
    samples per second on the machine that will run it (W-Net at ``wnet_samples_per_s_train``,
    default the same as the others). Returns hours per epoch count (keys "hours@<epochs>").
    """
    if min(samples_per_s_train, samples_per_s_eval) <= 0:
        raise ValueError(f"plan_budget: speeds must be > 0, got train {samples_per_s_train}, "
                         f"eval {samples_per_s_eval}")
    epochs = tuple(epochs or ((scale.max_epochs,) if scale.max_epochs else (60, 100)))
    wnet_speed = wnet_samples_per_s_train or samples_per_s_train
    n_train, n_val, n_test = (scale.sizes[k] for k in ("train", "val", "test"))
    runs = {model: count * sets for model, count in _runs_per_set(scale).items() if count}
    out: dict[str, float] = {}
    lines = [f"plan_budget({scale.name}): {scale.image_size} px, train/val/test {n_train}/{n_val}/{n_test} "
             f"per set, runs {runs}, train {samples_per_s_train:g} samples/s (W-Net {wnet_speed:g}), "
             f"eval {samples_per_s_eval:g} samples/s"]
    for n_epochs in epochs:
        seconds = 0.0
        for model, n_runs in runs.items():
            speed = wnet_speed if model in WNET_ARMS else samples_per_s_train
            per_epoch = n_train / speed + n_val / samples_per_s_eval
            seconds += n_runs * (n_epochs * per_epoch + n_test / samples_per_s_eval)
        out[f"hours@{n_epochs}"] = seconds / 3600
        lines.append(f"  {n_epochs:4d} epochs per run: {seconds / 3600:6.2f} h "
                     f"({sum(runs.values())} runs, {seconds / sum(runs.values()) / 60:.1f} min per run)")
    if verbose:
        print("\n".join(lines))
    return out
