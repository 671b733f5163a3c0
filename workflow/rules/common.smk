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


def sweep_targets(scale, names):
    """The sweep's outputs of each set that has the runs they read (rules/sweep.smk)."""
    out = []
    if "sweep" in names:
        out += [f"{RESULTS}/{scale}/sweep/{s}_gaps_snr.csv" for s in pair_sets(scale, ("A0", "A1"))]
    if "sweep_arms" in names:
        out += [f"{RESULTS}/{scale}/sweep/{s}_arms_gaps_snr.csv" for s in pair_sets(scale, ("A0-classmean", "A1-classmean"))]
    if "ablation" in names and any(t.model in ("A1", "A1-classmean") for t in planned_runs(scale)):
        out.append(f"{RESULTS}/{scale}/ablation.csv")
    if "sweep_ablation" in names:
        out += [str(ablation_outputs(f"{RESULTS}/{scale}/sweep", s, "A1")[0]) for s in pair_sets(scale, ("A1",))]
    if "sweep_class_ablation" in names:
        out += [str(ablation_outputs(f"{RESULTS}/{scale}/sweep", s, CLASSMEAN_ARM)[0])
                for s in pair_sets(scale, (CLASSMEAN_ARM,))]
    if "dark_pair" in names and get_scale(scale).baseline:
        out += [f"{RESULTS}/{scale}/sweep/{s}_dark_pair_time_of_day.csv" for s in pair_sets(scale, ("A0", "A1"))]
    return out


def targets(scale):
    names = config["targets"].get(scale, config["targets"]["default"])
    return run_targets(scale) + [AGGREGATE_OUTPUTS[name](scale)[0] for name in names if name in AGGREGATE_OUTPUTS
                                 and (name != "claims" or has_claims(scale))] + sweep_targets(scale, names)
