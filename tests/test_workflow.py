"""The Snakemake workflow (workflow/Snakefile): which jobs a change starts, on a copy of the checkout.

The copy holds the checkout's tracked files written in path order, as a fresh clone has them (git
sets file times in checkout order), and no .snakemake/ metadata.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("snakemake")


def _tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, check=True).stdout
    return sorted(p for p in out.decode().split("\0") if p and (ROOT / p).is_file())


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    if not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout")
    folder = tmp_path_factory.mktemp("clone")
    for name in _tracked_files():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / name, target)
    return folder


def _snakemake(folder: Path, *args: str, check: bool = True) -> str:
    env = {**os.environ, "PYTHONPATH": str(folder)}
    result = subprocess.run([sys.executable, "-m", "snakemake", *args], cwd=folder, env=env,
                            capture_output=True, text=True, timeout=600)
    if check and result.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result.stdout + result.stderr


def _jobs(output: str) -> dict[str, int]:
    """The dry run's job counts by rule ("Job stats"), {} when there is nothing to do."""
    if "Nothing to be done" in output:
        return {}
    table = output.split("Job stats:", 1)[1].split("total", 1)[0]
    return {rule: int(n) for rule, n in re.findall(r"^(\w+)\s+(\d+)\s*$", table, flags=re.M)}


def _listing(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.relative_to(folder).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and ".snakemake" not in p.parts}


def test_a_fresh_clone_of_a_finished_scale_has_nothing_to_do(clone):
    before = _listing(clone)
    output = _snakemake(clone, "-n", "medium", "converged", "converged_night3", "converged_night10")
    assert _jobs(output) == {}, output[-2000:]
    assert _listing(clone) == before  # wrote nothing


def _with_next_seed(scale: str, set_name: str, arm: str) -> str:
    """``--config`` for the committed seeds of ``arm`` on ``set_name`` and one more: a run not committed."""
    from rgbdvs.scales import SCALES

    seeds = SCALES[scale].seeds_of(set_name, arm)
    return "seeds=" + json.dumps({scale: {f"{set_name}/{arm}": [*seeds, max(seeds, default=-1) + 1]}})


def test_a_new_seed_starts_its_run_and_the_outputs_that_read_it(clone):
    from rgbdvs.scales import SCALES

    output = _snakemake(clone, "-n", "converged", "--config", _with_next_seed("converged", "B", "A1-classmean"))
    # its data set (not in the clone), training, test and commit, and what reads every run; its
    # DVS ablation and sweep scores alone (the sweep set is not in the clone), the ablation tables
    # and its set's class-mean pair; the sweep's DVS ablation of each of the arm's runs of the set
    # (kept in scratch) and its table; not Figure 3 (A0 and A1 only), Figure 4 (the paper's models'
    # first seeds), the A1 − A0 sweep nor A1's sweep ablation
    runs_of_the_arm = len(SCALES["converged"].seeds_of("B", "A1-classmean")) + 1
    assert _jobs(output) == {"data": 1, "train": 1, "evaluate": 1, "commit": 1, "table1": 1, "gaps": 1, "claims": 1,
                             "ablate": 1, "ablation": 1, "sweep_set": 1, "sweep_score": 1, "sweep_arms": 1,
                             "sweep_ablate": runs_of_the_arm, "sweep_class_ablation": 1, "runs_changed": 6,
                             "converged": 1}


def _drop_from_covered_runs(clone: Path, scale: str, tag: str) -> dict[Path, str]:
    """Takes ``tag`` out of each covered-runs list of ``scale`` that names it; the lists as they were."""
    before = {}
    for path in sorted((clone / "results" / scale / "covered_runs").glob("*.txt")):
        runs = path.read_text().split()
        if tag in runs:
            before[path] = path.read_text()
            path.write_text("".join(f"{r}\n" for r in runs if r != tag))
    return before


def test_a_committed_run_the_tables_were_not_made_from_remakes_them_and_what_they_lack(clone):
    from rgbdvs.scales import SCALES

    # as a run committed by an invocation that stopped before the tables: they were made without
    # it, and its test-set ablation is not there
    tag = "B_A1-classmean_seed2"
    ablation, aside = clone / "results" / "converged" / "ablation" / tag, clone / "ablation_aside"
    lists = _drop_from_covered_runs(clone, "converged", tag)
    shutil.move(ablation, aside)
    try:
        output = _snakemake(clone, "-n", "converged")
    finally:
        for path, text in lists.items():
            path.write_text(text)
        shutil.move(aside, ablation)
    assert {p.stem for p in lists} == {"table1", "gaps", "claims", "ablation", "sweep_arms_B", "sweep_class_ablation_B"}
    # each table that reads it, its test-set ablation (its test set is not in the clone) and the
    # sweep's DVS ablation of each of the arm's runs of the set; nothing trains, tests or commits
    runs_of_the_arm = len(SCALES["converged"].seeds_of("B", "A1-classmean"))
    assert _jobs(output) == {"runs_changed": len(lists), "table1": 1, "gaps": 1, "claims": 1, "data": 1, "ablate": 1,
                             "ablation": 1, "sweep_arms": 1, "sweep_set": 1, "sweep_ablate": runs_of_the_arm,
                             "sweep_class_ablation": 1, "converged": 1}, output[-2000:]


def test_a_table_made_from_other_runs_is_made_again_once_from_the_runs_it_reads(clone):
    folder = clone / "results" / "converged"
    listed = folder / "covered_runs" / "table1.txt"
    text = listed.read_text()
    outputs = ["table1.csv", "table1.md", "test_results.csv"]
    committed = {name: (folder / name).read_bytes() for name in outputs}
    listed.write_text("".join(f"{r}\n" for r in text.split()[1:]))  # made before its first run joined
    try:
        jobs = _jobs(_snakemake(clone, "-n", "converged"))
        _snakemake(clone, "converged", "--cores", "2")
    finally:
        made, listed_now = {name: (folder / name).read_bytes() for name in outputs}, listed.read_text()
        listed.write_text(text)
    assert jobs == {"runs_changed": 1, "table1": 1, "converged": 1}
    assert listed_now == text and made == committed
    assert _jobs(_snakemake(clone, "-n", "converged")) == {}
    listed.write_text("".join(f"{r}\n" for r in text.split()[1:]))  # the same list once more (a checkout)
    try:
        again = _jobs(_snakemake(clone, "-n", "converged"))
    finally:
        listed.write_text(text)
    assert again == jobs


@pytest.mark.parametrize("set_name, arm", [("B", "W-Net-sgd"), ("B", "W-Net-sgd-zerohead")])
def test_a_wnet_recipe_arms_seed_trains_tests_and_commits_and_reruns_only_the_tables_and_claims(clone, set_name, arm):
    output = _snakemake(clone, "-n", "converged", "--config", _with_next_seed("converged", set_name, arm))
    # not Figure 3 (A0 and A1), Figure 4 (the paper's models), the DVS ablations nor the sweep (A0/A1 and
    # the class-mean arms)
    assert _jobs(output) == {"data": 1, "train": 1, "evaluate": 1, "commit": 1, "table1": 1, "gaps": 1, "claims": 1,
                             "runs_changed": 3, "converged": 1}
    assert f"--scale converged --model {arm} --set {set_name} " in output  # the arm's own TrainConfig


def test_a_changed_setting_retrains_the_runs_it_changes(clone):
    scales = clone / "rgbdvs" / "scales.py"
    text = scales.read_text()
    assert text.count("wnet_max_epochs=30,") == 1  # the converged scale's W-Net cap
    try:
        scales.write_text(text.replace("wnet_max_epochs=30,", "wnet_max_epochs=40,"))
        jobs = _jobs(_snakemake(clone, "-n", "converged"))
    finally:
        scales.write_text(text)
    # W-Net of both sets retrains; Figure 4 draws its weights from both test sets
    assert jobs == {"data": 2, "train": 2, "evaluate": 2, "commit": 2, "table1": 1, "figure4": 1, "gaps": 1,
                    "claims": 1, "converged": 1}


def test_a_changed_source_reruns_the_jobs_that_ran_here_and_forcing_reproduces_the_committed_bytes(clone):
    folder = clone / "results" / "converged"
    outputs = ["table1.csv", "table1.md", "test_results.csv"]
    committed = {name: (folder / name).read_bytes() for name in outputs}
    _snakemake(clone, "results/converged/table1.csv", "--cores", "2", "--forcerun", "table1")
    assert {name: (folder / name).read_bytes() for name in outputs} == committed
    assert _jobs(_snakemake(clone, "-n", "converged")) == {}  # recorded: nothing more to do
    source = clone / "rgbdvs" / "analysis" / "tables.py"
    text = source.read_text()
    try:
        source.write_text(text + "\n# a change\n")
        output = _snakemake(clone, "-n", "converged")
    finally:
        source.write_text(text)
    # Table 1 ran here, so its recorded sources differ; the other outputs reading the module came
    # with the clone (no record here): taken as committed
    assert _jobs(output) == {"table1": 1, "converged": 1}, output[-2000:]


def test_a_stopped_training_resumes_where_it_stopped_when_its_job_runs_again(clone):
    from rgbdvs.checkpoint import load_checkpoint

    scales = clone / "rgbdvs" / "scales.py"
    text = scales.read_text()
    small = '        sizes={"train": 16, "val": 8, "test": 8},\n        max_epochs=4,'
    assert text.count('        sizes={"train": 48, "val": 16, "test": 16},\n        max_epochs=4,') == 1
    scales.write_text(text.replace('        sizes={"train": 48, "val": 16, "test": 16},\n        max_epochs=4,', small))
    target = "runs/ci/eval/A_A0_seed0/fps.json"  # its data set, training and test (a smaller ci)
    env = {**os.environ, "PYTHONPATH": str(clone)}
    try:
        job = subprocess.Popen([sys.executable, "-m", "snakemake", target, "--cores", "2"], cwd=clone, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            deadline = time.monotonic() + 400  # the set's generation, then the first epoch
            while not list(clone.glob("runs/ci/train/A/A0/seed0-*/last.pt")) and job.poll() is None \
                    and time.monotonic() < deadline:
                time.sleep(0.05)
            os.killpg(job.pid, signal.SIGTERM)  # as a cluster's preemption or Ctrl-C stops it
        finally:
            job.wait(timeout=120)
        (folder,) = [p.parent for p in clone.glob("runs/ci/train/A/A0/seed0-*/last.pt")]
        stopped_after = len(load_checkpoint(folder / "last.pt")["log"])
        assert 1 <= stopped_after < 4 and not (folder / "finished.json").exists()
        _snakemake(clone, "--unlock")  # a stopped Snakemake leaves its lock on the folder
        _snakemake(clone, target, "--cores", "2")
        # once committed, the run is a source: its commit job declares no inputs from then on, and
        # Table 1 still asks for every run it reads
        _snakemake(clone, "results/ci/runs/A_A0_seed0/manifest.json", "--cores", "2")
        jobs = _jobs(_snakemake(clone, "-n", "results/ci/table1.csv"))
    finally:
        scales.write_text(text)
    log = (clone / "runs" / "ci" / "logs" / f"train_A_A0_{folder.name}.log").read_text()
    assert f"after epoch {stopped_after}" in log  # resumed, not restarted
    assert len((folder / "log.csv").read_text().strip().splitlines()) == 1 + 4
    assert (clone / target).is_file()
    assert jobs == {"data": 1, "train": 5, "evaluate": 5, "commit": 5, "table1": 1}


def test_a_dataset_in_the_authors_layout_trains_tests_and_commits_keyed_by_its_content(clone):
    given = ("--config", "data_root=data_stub", "results=results_stub", "scratch=runs_stub")
    target = "results_stub/ci/runs/A_A0_seed0/manifest.json"
    _snakemake(clone, target, "--cores", "2", *given)
    key = json.loads((clone / "runs_stub" / "ci" / "data" / "A.data_key.json").read_text())
    assert set(key) == {"set", "fingerprint"}  # checked and keyed by its content, nothing generated
    assert json.loads((clone / target).read_text())["key"]["data"] == key
    assert not (clone / "runs_stub" / "ci" / "data" / "A").exists()
    assert _jobs(_snakemake(clone, "-n", target, *given)) == {}  # committed: a source
    refused = _snakemake(clone, "-n", target, "--config", "data_root=data_stub", check=False)
    assert "give its own results and scratch folders" in refused  # results/ and runs/ are the synthetic runs'
