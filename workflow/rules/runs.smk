# One run: its data set, training, test and committed form.


rule data:
    output:
        f"{SCRATCH}/{{scale}}/data/{{set}}.data_key.json",
    params:
        folder=lambda w: f"{SCRATCH}/{w.scale}/data/{w.set}",
        # data_root: checked (every file, all problems at once) and keyed by its content
        given=f"--given {DATA_ROOT} --fingerprints {SCRATCH}/fingerprints" if DATA_ROOT is not None else "",
        code=sources(*DATA_CODE),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=60,
    log:
        f"{SCRATCH}/{{scale}}/logs/data_{{set}}.log",
    shell:
        "{PYTHON} -m rgbdvs data --scale {wildcards.scale} --set {wildcards.set} --out {params.folder} {params.given} "
        "--quiet > {log} 2>&1"


def train_runtime(w):
    """Minutes for a training job: 1.5× the longest committed run of its model at its scale, else 24 h."""
    from rgbdvs.runs import longest_run_minutes

    minutes = longest_run_minutes(Path(RESULTS, w.scale, "runs"), w.model)
    return int(1.5 * minutes) + 10 if minutes else 24 * 60


def launcher(w, resources):
    gpus = int(resources.get("gpu", 0) or 0)
    return (f"torchrun --standalone --nproc_per_node {gpus} -m rgbdvs train --sync-bn" if gpus > 1
            else f"{PYTHON} -m rgbdvs train")


rule train:
    input:
        ancient(f"{SCRATCH}/{{scale}}/data/{{set}}.data_key.json"),
    # finished.json, written when the run ends: best.pt and last.pt are rewritten every epoch, so a
    # stopped job leaves them behind and the same job resumes from last.pt
    output:
        f"{SCRATCH}/{{scale}}/train/{{set}}/{{model}}/seed{{seed}}-{{key}}/finished.json",
    params:
        data=lambda w: data_folder(w.scale, w.set),
        folder=lambda w, output: Path(output[0]).parent,
        precision=lambda w: precision(w.scale),
        launcher=launcher,
        settings=lambda w: committed.key_hash(run_key(w.scale, tag_of(w))),
        # an unfinished state another machine saved and committed (rgbdvs.partial), resumed from
        partial=lambda w: f"--partial {RESULTS}/{w.scale}/partial/{tag_of(w)}" if DATA_ROOT is None else "",
        code=sources(*TRAIN_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    resources:
        mem_mb=8000,
        runtime=train_runtime,
        gpu=config["gpus"],
    log:
        f"{SCRATCH}/{{scale}}/logs/train_{TAG}-{{key}}.log",
    benchmark:
        f"{SCRATCH}/{{scale}}/benchmarks/train_{TAG}-{{key}}.tsv"
    shell:
        "{params.launcher} --scale {wildcards.scale} --model {wildcards.model} --set {wildcards.set} "
        "--seed {wildcards.seed} --precision {params.precision} --device {config[device]} "
        "--data {params.data} --out {params.folder} {params.partial} --quiet > {log} 2>&1"


rule evaluate:
    input:
        finished=lambda w: f"{train_dir(w.scale, tag_of(w))}/finished.json",
        data=ancient(f"{SCRATCH}/{{scale}}/data/{{set}}.data_key.json"),
    output:
        f"{SCRATCH}/{{scale}}/eval/{TAG}/fps.json",
    params:
        folder=lambda w, output: Path(output[0]).parent,
        data=lambda w: data_folder(w.scale, w.set),
        best=lambda w, input: Path(input.finished).parent / "best.pt",
        precision=lambda w: precision(w.scale),
        code=sources(*EVAL_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=60,
    log:
        f"{SCRATCH}/{{scale}}/logs/evaluate_{TAG}.log",
    shell:
        "{PYTHON} -m rgbdvs evaluate --scale {wildcards.scale} --run {wildcards.set}_{wildcards.model}_seed{wildcards.seed} "
        "--checkpoint {params.best} --data {params.data} --out {params.folder} --precision {params.precision} "
        "--device {config[device]} --quiet > {log} 2>&1"


def commit_inputs(w):
    """Nothing for a run committed as its key asks (a source), else its training and its test."""
    tag = tag_of(w)
    if is_committed(w.scale, tag):
        return {}
    return {"finished": f"{train_dir(w.scale, tag)}/finished.json", "eval": f"{SCRATCH}/{w.scale}/eval/{tag}/fps.json"}


# Its one output is the manifest, written last: a failed job leaves no manifest to vouch for a mix.
rule commit:
    input:
        unpack(commit_inputs),
    output:
        f"{RESULTS}/{{scale}}/runs/{TAG}/manifest.json",
    params:
        train=lambda w: train_dir(w.scale, tag_of(w)),
        eval=lambda w: f"{SCRATCH}/{w.scale}/eval/{tag_of(w)}",
        precision=lambda w: precision(w.scale),
        given=lambda w: f"--data-key {data_key(w.scale, w.set)}" if DATA_ROOT is not None else "",
    localrule: True
    shell:
        "{PYTHON} -m rgbdvs commit --scale {wildcards.scale} --run {wildcards.set}_{wildcards.model}_seed{wildcards.seed} "
        "--train-dir {params.train} --eval-dir {params.eval} --results {RESULTS}/{wildcards.scale} "
        "--precision {params.precision} --device {config[device]} {params.given}"
