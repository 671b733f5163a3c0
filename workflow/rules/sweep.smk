# The degradation sweep beyond the paper (rgbdvs.analysis.sweep_outputs): each run scored on its
# set's sweep test set, one file per run (a run that joins is the only one scored), the pairs'
# gaps by RGB SNR and night light, and a darker-night scale's pair against its baseline's.
SWEEP_CODE = EVAL_CODE + ("analysis", "cli/sweep.py")


rule sweep_set:
    output:
        f"{SCRATCH}/{{scale}}/sweep/{{set}}/sweep_key.json",
    params:
        folder=lambda w, output: Path(output[0]).parent,
        code=sources(*DATA_CODE),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=120,
    log:
        f"{SCRATCH}/{{scale}}/logs/sweep_set_{{set}}.log",
    shell:
        "{PYTHON} -m rgbdvs sweep set --scale {wildcards.scale} --set {wildcards.set} --sweep {params.folder} --quiet > {log} 2>&1"


def sweep_score_inputs(w):
    """The run, and the sweep set where it is here or the scores are to be made: a run scored
    already does not wait for a sweep set a fresh clone lacks (a forced rescoring there makes it
    in the job), so a new set's generation rescores no committed run."""
    tag, key = tag_of(w), f"{SCRATCH}/{w.scale}/sweep/{w.set}/sweep_key.json"
    scored = is_committed(w.scale, tag) and Path(sweep_scores(w.scale, [tag])[0]).is_file()
    return {"run": run_inputs(w.scale, [tag]), "sweep": scratch_inputs([key], scored)}


rule sweep_score:
    input:
        unpack(sweep_score_inputs),
    output:
        f"{RESULTS}/{{scale}}/sweep/eval/{TAG}_per_sample.csv",
    params:
        sweep=lambda w: f"{SCRATCH}/{w.scale}/sweep/{w.set}",
        precision=lambda w: precision(w.scale),
        code=sources(*SWEEP_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=120,
        gpu=config["gpus"],
    log:
        f"{SCRATCH}/{{scale}}/logs/sweep_score_{TAG}.log",
    shell:
        "{PYTHON} -m rgbdvs sweep score --scale {wildcards.scale} --set {wildcards.set} "
        "--run {wildcards.set}_{wildcards.model}_seed{wildcards.seed} --sweep {params.sweep} "
        "--results {RESULTS}/{wildcards.scale} --precision {params.precision} --device {config[device]} --quiet > {log} 2>&1"


def pair_rule_inputs(name):
    def inputs(w):
        tags = set_runs(w.scale, name, w.set)
        return {"runs": run_inputs(w.scale, tags), "scores": sweep_scores(w.scale, tags),
                "changed": coverage(w.scale, f"{name}_{w.set}")}

    return inputs


def pair_outputs(prefix):
    return [f"{RESULTS}/{{scale}}/sweep/{{set}}_{prefix}{name}" for name in
            ("gaps_snr.csv", "gaps_night_light.csv", "sweep.png", "sweep_night_light.png")]


rule sweep_gaps:
    input:
        unpack(pair_rule_inputs("sweep")),
    output:
        pair_outputs(""),
        record=covered_runs("{scale}", "sweep_{set}"),
    params:
        runs=lambda w: runs_arg(w.scale, set_runs(w.scale, "sweep", w.set)),
        code=sources(*SWEEP_CODE),
        scale=lambda w: scale_settings(w.scale),
    localrule: True
    shell:
        "{PYTHON} -m rgbdvs sweep pair --scale {wildcards.scale} --set {wildcards.set} --results {RESULTS}/{wildcards.scale} "
        "--runs {params.runs}" + RECORD


rule sweep_arms:
    input:
        unpack(pair_rule_inputs("sweep_arms")),
    output:
        pair_outputs("arms_"),
        record=covered_runs("{scale}", "sweep_arms_{set}"),
    params:
        runs=lambda w: runs_arg(w.scale, set_runs(w.scale, "sweep_arms", w.set)),
        code=sources(*SWEEP_CODE),
        scale=lambda w: scale_settings(w.scale),
    localrule: True
    shell:
        "{PYTHON} -m rgbdvs sweep pair --pair arms_ --scale {wildcards.scale} --set {wildcards.set} "
        "--results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD


def dark_pair_inputs(w):
    tags = set_runs(w.scale, "dark_pair", w.set)
    baseline = get_scale(w.scale).baseline
    return {"runs": run_inputs(w.scale, tags), "scores": sweep_scores(w.scale, tags),
            "baseline": [ancient(p) for p in sweep_scores(baseline, tags)],
            "changed": coverage(w.scale, f"dark_pair_{w.set}")}


rule dark_pair:
    input:
        unpack(dark_pair_inputs),
    output:
        [f"{RESULTS}/{{scale}}/sweep/{{set}}_dark_pair_{what}.csv" for what in ("time_of_day", "night_light", "snr", "read_noise")],
        f"{RESULTS}/{{scale}}/sweep/{{set}}_dark_pair.png",
        f"{RESULTS}/{{scale}}/sweep/{{set}}_dark_pair_read_noise.png",
        record=covered_runs("{scale}", "dark_pair_{set}"),
    params:
        runs=lambda w: runs_arg(w.scale, set_runs(w.scale, "dark_pair", w.set)),
        baseline=lambda w: f"{RESULTS}/{get_scale(w.scale).baseline}",
        code=sources(*SWEEP_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    shell:
        "{PYTHON} -m rgbdvs sweep dark-pair --scale {wildcards.scale} --set {wildcards.set} "
        "--results {RESULTS}/{wildcards.scale} --baseline-results {params.baseline} --runs {params.runs}" + RECORD


# The sweep's DVS ablations: A1 and the class-mean A1 arm on the sweep set intact and with their
# DVS changed, one scratch folder per run (not committed: about 1.2 MB of tables a run), and each
# model's tables over its runs. A committed table does not wait for the scratch folders a fresh
# clone lacks; a run that joins has all of its set's runs ablated again.
def sweep_ablation_of(scale, tag):
    return f"{SCRATCH}/{scale}/sweep/ablation/{tag}/changes.csv"


def sweep_ablate_inputs(w):
    """The run, and the sweep set unless its model's table is there, made from the runs it reads now,
    all committed (then nothing asks for the ablation, and a sweep set made for another job starts none)."""
    tag, key = tag_of(w), f"{SCRATCH}/{w.scale}/sweep/{w.set}/sweep_key.json"
    tags = runs_of(w.scale, w.set, (w.model,))
    table = ablation_outputs(f"{RESULTS}/{w.scale}/sweep", w.set, w.model)[0]
    done = (Path(table).is_file() and all_committed(w.scale, tags)
            and not coverage(w.scale, f"{ABLATION_TABLES[w.model]}_{w.set}"))
    return {"run": run_inputs(w.scale, [tag]), "sweep": scratch_inputs([key], done)}


rule sweep_ablate:
    input:
        unpack(sweep_ablate_inputs),
    output:
        f"{SCRATCH}/{{scale}}/sweep/ablation/{TAG}/changes.csv",
    params:
        sweep=lambda w: f"{SCRATCH}/{w.scale}/sweep/{w.set}",
        ablations=lambda w: f"{SCRATCH}/{w.scale}/sweep/ablation",
        code=sources(*SWEEP_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=180,
        gpu=config["gpus"],
    log:
        f"{SCRATCH}/{{scale}}/logs/sweep_ablate_{TAG}.log",
    shell:
        "{PYTHON} -m rgbdvs sweep ablate --scale {wildcards.scale} --set {wildcards.set} "
        "--run {wildcards.set}_{wildcards.model}_seed{wildcards.seed} --sweep {params.sweep} "
        "--results {RESULTS}/{wildcards.scale} --ablations {params.ablations} --device {config[device]} --quiet > {log} 2>&1"


# each ablated model's table, by its rule's name
ABLATION_TABLES = {SET_MODELS[name][0]: name for name in ("sweep_ablation", "sweep_class_ablation")}


def sweep_ablation_rule(model):
    def inputs(w):
        tags = runs_of(w.scale, w.set, (model,))
        return {"runs": run_inputs(w.scale, tags), "ablations": [sweep_ablation_of(w.scale, t) for t in tags],
                "changed": coverage(w.scale, f"{ABLATION_TABLES[model]}_{w.set}")}

    return inputs


for _model, _name in ABLATION_TABLES.items():

    rule:
        name:
            _name
        input:
            unpack(sweep_ablation_rule(_model)),
        output:
            [str(p) for p in ablation_outputs(f"{RESULTS}/{{scale}}/sweep", "{set}", _model)],
            record=covered_runs("{scale}", f"{_name}_{{set}}"),
        params:
            runs=lambda w, model=_model: runs_arg(w.scale, runs_of(w.scale, w.set, (model,))),
            ablations=lambda w: f"{SCRATCH}/{w.scale}/sweep/ablation",
            model=_model,
            code=sources(*SWEEP_CODE),
            scale=lambda w: scale_settings(w.scale),
        threads: config["threads"]
        shell:
            "{PYTHON} -m rgbdvs sweep ablation --scale {wildcards.scale} --set {wildcards.set} --model {params.model} "
            "--results {RESULTS}/{wildcards.scale} --ablations {params.ablations} --runs {params.runs}" + RECORD
