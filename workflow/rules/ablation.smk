# The DVS ablation of the test set (rgbdvs.analysis.ablation_outputs): each A1 and class-mean A1
# run ablated once, stored per run, so that a run that joins is the only one ablated; the tables
# over every such run. The sweep's ablations: rules/sweep.smk.
def ablation_of(scale, tag):
    return f"{RESULTS}/{scale}/ablation/{tag}/changes.csv"


def ablate_inputs(w):
    """The run, and its test set where it is here or the ablation is to be made."""
    tag = tag_of(w)
    done = is_committed(w.scale, tag) and Path(ablation_of(w.scale, tag)).is_file()
    return {"run": run_inputs(w.scale, [tag]), "data": scratch_inputs([data_key(w.scale, w.set)], done)}


rule ablate:
    input:
        unpack(ablate_inputs),
    output:
        f"{RESULTS}/{{scale}}/ablation/{TAG}/changes.csv",
    params:
        data=lambda w: data_folder(w.scale, w.set),
        code=sources(*EVAL_CODE, "analysis", "cli/ablate.py"),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    resources:
        mem_mb=4000,
        runtime=60,
        gpu=config["gpus"],
    log:
        f"{SCRATCH}/{{scale}}/logs/ablate_{TAG}.log",
    shell:
        "{PYTHON} -m rgbdvs ablate run --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} "
        "--run {wildcards.set}_{wildcards.model}_seed{wildcards.seed} --data {params.data} --device {config[device]} "
        "--quiet > {log} 2>&1"


def ablation_inputs(w):
    tags = ablated_runs(w.scale)
    return {"runs": run_inputs(w.scale, tags),
            "ablations": [ancient(ablation_of(w.scale, t)) if is_committed(w.scale, t) else ablation_of(w.scale, t)
                          for t in tags],
            "changed": coverage(w.scale, "ablation")}


rule ablation:
    input:
        unpack(ablation_inputs),
    output:
        f"{RESULTS}/{{scale}}/ablation.csv",
        f"{RESULTS}/{{scale}}/ablation_ci.csv",
        record=covered_runs("{scale}", "ablation"),
    params:
        runs=lambda w: runs_arg(w.scale, ablated_runs(w.scale)),
        code=sources("analysis", "cli/ablate.py"),
    threads: config["threads"]
    shell:
        "{PYTHON} -m rgbdvs ablate table --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD
