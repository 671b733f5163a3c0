# Paths, the plan of each scale's runs, and which inputs a job declares.
#
# Committed files enter the graph as sources. A committed run (results/<scale>/runs/<tag>/, whose
# manifest matches the run's key and files: rgbdvs.committed) makes its commit job declare no
# inputs, so nothing trains or tests it again; aggregates read committed manifests as ancient()
# inputs, so git's checkout times start nothing. Snakemake runs no job for an input that is merely
# missing while its output exists, so a present figure does not wait for a data set a fresh clone
# lacks, and each scale's target names the leaves of every run still to commit (run_targets).
#
# Sources: a rule's params hold the sha256 of the package sources its output depends on, so a
# changed source reruns the jobs that Snakemake ran here (the params rerun trigger); outputs that
# came committed with the clone are taken as they are until forced (--forcerun RULE).
import functools
import hashlib
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

sys.path.insert(0, str(Path(workflow.basedir).parent))  # this checkout's rgbdvs, as the jobs run it

from rgbdvs import committed, partial
from rgbdvs.analysis.sweep_outputs import ablation_outputs
from rgbdvs.constants import ARMS, CLASSMEAN_ARM
from rgbdvs.runs import RunTag
from rgbdvs.scales import SCALES, get_scale
from rgbdvs.splits import SETS

RESULTS, SCRATCH = config["results"], config["scratch"]
DATA_ROOT = config.get("data_root") or None
if DATA_ROOT is not None:
    if not Path(DATA_ROOT).is_dir():
        raise WorkflowError(f"data_root={DATA_ROOT}: no such folder")
    if "results" == RESULTS or "runs" == SCRATCH:
        raise WorkflowError(f"data_root={DATA_ROOT}: give its own results and scratch folders (results/ and runs/ "
                            f"hold the synthetic runs), e.g. --config data_root={DATA_ROOT} results=results_carla "
                            f"scratch=runs_carla")
PACKAGE = Path(workflow.basedir).parent / "rgbdvs"
PYTHON = sys.executable
TAG = "{set}_{model}_seed{seed}"


wildcard_constraints:
    scale="|".join(SCALES),
    set="A|B",
    model="|".join(m.replace("-", "\\-") for m in ARMS),
    seed=r"\d+",
    key="[0-9a-f]{8}",
    name=r"[\w\-]+",


def precision(scale):
    return config["precision"].get(scale, config["precision"]["default"])


def planned_runs(scale_name):
    """The runs of a scale (``Scale.planned_runs``), with the seeds --config gives."""
    return get_scale(scale_name).planned_runs(seeds=config.get("seeds", {}).get(scale_name, {}))


def tag_of(w):
    return RunTag(w.set, w.model, int(w.seed))


@functools.cache
def fingerprint(set_name):
    """The content hash of set ``set_name`` of data_root (validate.fingerprint_dataset; its file
    digests cached in the scratch folder), None for the synthetic sets (keyed by their settings)."""
    if DATA_ROOT is None:
        return None
    from rgbdvs.validate import fingerprint_dataset

    return fingerprint_dataset(Path(DATA_ROOT), sets=(set_name,), cache_dir=Path(SCRATCH) / "fingerprints")


@functools.cache
def run_key(scale, tag):
    return committed.run_key(get_scale(scale), tag, precision(scale), fingerprint=fingerprint(tag.set))


def train_dir(scale, tag):
    """A run's scratch folder, named by its key (partial.run_folder)."""
    return partial.run_folder(Path(SCRATCH), get_scale(scale), tag, precision(scale),
                              fingerprint=fingerprint(tag.set)).as_posix()


def data_folder(scale, set_name):
    """Where a job reads set ``set_name``: data_root, else the scale's generated set."""
    return DATA_ROOT if DATA_ROOT is not None else f"{SCRATCH}/{scale}/data/{set_name}"


def committed_dir(scale, tag):
    return f"{RESULTS}/{scale}/runs/{tag}"


def manifest(scale, tag):
    return f"{committed_dir(scale, tag)}/{committed.MANIFEST}"


@functools.cache
def is_committed(scale, tag):
    found, _ = committed.check(Path(committed_dir(scale, tag)), run_key(scale, tag))
    return found is not None


def published(scale, tag):
    """A run's published evaluation, for a scale that keeps no committed run folders (medium)."""
    return f"{RESULTS}/{scale}/eval/{tag}_summary.csv"


def keeps_no_run_folder(scale, tag):
    """A run of a scale that publishes its evaluation but keeps no committed run folder (medium)."""
    return not Path(committed_dir(scale, tag)).exists() and Path(published(scale, tag)).is_file()


def run_inputs(scale, tags):
    """What an aggregate reads of its runs: a committed run's manifest, or the published evaluation
    of a scale that keeps no run folders, as ancient (git's file times start nothing); the manifest
    of a run still to commit as it is, so that its commit job reruns what reads it (Snakemake
    reruns nothing for an ancient input that a job rewrites)."""
    def one(t):
        if keeps_no_run_folder(scale, t):
            return ancient(published(scale, t))
        return ancient(manifest(scale, t)) if is_committed(scale, t) else manifest(scale, t)

    return [one(t) for t in tags]


def all_committed(scale, tags):
    return all(is_committed(scale, t) or Path(published(scale, t)).is_file() for t in tags)


def data_key(scale, set_name):
    return f"{SCRATCH}/{scale}/data/{set_name}.data_key.json"


def scratch_inputs(paths, done):
    """Scratch inputs (data or sweep sets) as a job that reads them declares them: where they are
    here or the job is not ``done``; a done job does not wait for sets a fresh clone lacks (an
    ancient input that is missing and made reruns what reads it)."""
    return [ancient(p) for p in paths] if not done or all(Path(p).is_file() for p in paths) else []


@functools.cache
def sources(*names):
    """sha256 of the package sources (files or folders under rgbdvs/) an output depends on."""
    digest = hashlib.sha256()
    for name in names:
        path = PACKAGE / name
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(f.relative_to(PACKAGE).as_posix().encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def scale_settings(scale):
    """The scale's settings but its seed lists (``Scale.settings_hash``): a seed that joins reruns
    its own jobs and the aggregates (whose run lists are params), not every other run's."""
    return get_scale(scale).settings_hash()


DATA_CODE = ("constants.py", "splits.py", "encoding.py", "events.py", "data.py", "synthetic", "cli/data.py")
TRAIN_CODE = DATA_CODE + ("models", "losses.py", "metrics.py", "batching.py", "checkpoint.py", "rng.py",
                          "train.py", "precision.py", "distributed.py", "cli/train.py")
EVAL_CODE = TRAIN_CODE + ("evaluate.py", "cli/evaluate.py")


AGGREGATE_OUTPUTS = {
    "table1": lambda s: [f"{RESULTS}/{s}/table1.csv", f"{RESULTS}/{s}/table1.md", f"{RESULTS}/{s}/test_results.csv"],
    "figure3": lambda s: [f"{RESULTS}/{s}/figure3.png"],
    "figure4": lambda s: [f"{RESULTS}/{s}/figure4.png", f"{RESULTS}/{s}/figure4_samples.json"],
    "gaps": lambda s: [f"{RESULTS}/{s}/gaps.csv", f"{RESULTS}/{s}/gaps.png"],
    "claims": lambda s: [f"{RESULTS}/{s}/claims.csv", f"{RESULTS}/{s}/claims.md"],
}
AGGREGATE_CODE = ("runs.py", "analysis", "cli/aggregate.py")


def has_claims(scale):
    from rgbdvs.analysis.aggregate import has_claims as any_claims

    return any_claims(planned_runs(scale))


def run_targets(scale):
    """Every planned run not committed as its key asks: its training, test and commit. They are
    asked for by name because Snakemake reruns nothing for an input that is merely missing while
    the output that reads it is present (a new seed, a changed setting)."""
    leaves = []
    for tag in planned_runs(scale):
        if not is_committed(scale, tag) and not keeps_no_run_folder(scale, tag):
            leaves += [f"{train_dir(scale, tag)}/finished.json", f"{SCRATCH}/{scale}/eval/{tag}/fps.json",
                       manifest(scale, tag)]
    return leaves


def runs_of(scale, set_name, models):
    return [t for t in planned_runs(scale) if t.set == set_name and t.model in models]


def sweep_scores(scale, tags):
    """Each run's sweep scores: ancient where the run is committed (git's file times start nothing),
    as they are where its scoring runs in this invocation."""
    paths = [f"{RESULTS}/{scale}/sweep/eval/{t}_per_sample.csv" for t in tags]
    return [ancient(p) if is_committed(scale, t) else p for p, t in zip(paths, tags)]


def pair_sets(scale, models):
    """The sets with runs of both models of a pair, where the scale has a sweep (of synthetic data)."""
    if not get_scale(scale).sweep_samples or DATA_ROOT is not None:
        return []
    return [s for s in get_scale(scale).sets if all(runs_of(scale, s, (m,)) for m in models)]


def figure3_runs(scale):
    from rgbdvs.analysis.aggregate import figure3_runs as runs

    return runs(planned_runs(scale))


def figure4_runs(scale):
    """The runs Figure 4 draws (the paper's models' first seeds): its inputs and its --runs, so
    that a seed joining another model does not redraw it."""
    from rgbdvs.analysis.aggregate import figure4_runs as runs

    return list(runs(planned_runs(scale)).values())


ABLATED_MODELS = ("A1", "A1-classmean")


def ablated_runs(scale):
    """The runs whose test-set DVS ablation the ablation tables read (rules/ablation.smk)."""
    return [t for t in planned_runs(scale) if t.model in ABLATED_MODELS]


# The models each set's sweep output reads, by its target in config (rules/sweep.smk).
SET_MODELS = {"sweep": ("A0", "A1"), "sweep_arms": ("A0-classmean", "A1-classmean"), "dark_pair": ("A0", "A1"),
              "sweep_ablation": ("A1",), "sweep_class_ablation": (CLASSMEAN_ARM,)}


def set_runs(scale, name, set_name):
    """The runs of set ``set_name`` that its sweep output ``name`` (a key of SET_MODELS) reads."""
    return runs_of(scale, set_name, SET_MODELS[name])


@functools.cache
def aggregates(scale):
    """The aggregate outputs the scale's target builds (config targets): {name: (first output, the
    runs it reads)}, named as its covered-runs list is: the rule's name in config, with the set for
    each set's sweep output (made for each set that has the runs it reads, rules/sweep.smk)."""
    names = config["targets"].get(scale, config["targets"]["default"])
    out = {}
    for name in names:
        if name in AGGREGATE_OUTPUTS and (name != "claims" or has_claims(scale)):
            tags = {"figure3": figure3_runs, "figure4": figure4_runs}.get(name, planned_runs)(scale)
            out[name] = (AGGREGATE_OUTPUTS[name](scale)[0], tags)
    sweep = f"{RESULTS}/{scale}/sweep"
    firsts = {"sweep": lambda s: f"{sweep}/{s}_gaps_snr.csv",
              "sweep_arms": lambda s: f"{sweep}/{s}_arms_gaps_snr.csv",
              "sweep_ablation": lambda s: str(ablation_outputs(sweep, s, "A1")[0]),
              "sweep_class_ablation": lambda s: str(ablation_outputs(sweep, s, CLASSMEAN_ARM)[0])}
    if get_scale(scale).baseline:
        firsts["dark_pair"] = lambda s: f"{sweep}/{s}_dark_pair_time_of_day.csv"
    for name, first in firsts.items():
        if name in names:
            for s in pair_sets(scale, SET_MODELS[name]):
                out[f"{name}_{s}"] = (first(s), set_runs(scale, name, s))
    if "ablation" in names and ablated_runs(scale):
        out["ablation"] = (f"{RESULTS}/{scale}/ablation.csv", ablated_runs(scale))
    return out


# Which runs each aggregate was made from. File times cannot tell (a committed run reads as ancient,
# and a fresh clone has no metadata for the params rerun trigger), so a run committed by an
# invocation that did not remake the tables, or a seed that joins or leaves, would leave them as they
# are. Each aggregate job writes the list of the runs it read beside its outputs; where that list
# is missing or differs from the runs it reads now, its input gains a scratch file that the scale's
# target asks for, made in the invocation and so newer than the outputs: the job, with what it
# reads that is missing (a run's ablation), runs again.
def covered_runs(scale, name):
    """The committed list (one run tag a line) of the runs the aggregate ``name`` was made from."""
    return f"{RESULTS}/{scale}/covered_runs/{name}.txt"


def coverage(scale, name):
    """The input of aggregate ``name``: where it was made from other runs than it reads now, a
    scratch file named by the list, the runs and the outputs' time, so that each such state has its
    own, missing until this invocation (a file made for an earlier state, and kept because the
    target reads it, starts nothing); nothing otherwise."""
    first, tags = aggregates(scale).get(name, (None, ()))
    if first is None or not Path(first).is_file():
        return []  # made in any case
    listed = Path(covered_runs(scale, name))
    runs = "\n".join(str(t) for t in tags) + "\n"
    text = listed.read_text() if listed.is_file() else None
    if text is not None and text.split() == runs.split():
        return []
    state = f"{text}\0{runs}\0{Path(first).stat().st_mtime_ns}".encode()
    return [f"{SCRATCH}/{scale}/covered_runs/{name}-{hashlib.sha256(state).hexdigest()[:12]}.changed"]


# The aggregate rules' shell ends with it: the runs it read (its --runs), written once it succeeded.
RECORD = " && printf '%s\\n' {params.runs} > {output.record}"


def targets(scale):
    outputs = aggregates(scale)
    return (run_targets(scale) + [first for first, _ in outputs.values()]
            + [p for name in outputs for p in coverage(scale, name)])
