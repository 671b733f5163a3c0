# Table 1, Figures 3 and 4, the gaps and the claims of a scale's runs (rgbdvs.analysis.aggregate).

# An aggregate made from other runs than it reads now (rules/common.smk, coverage): a file newer
# than its outputs.
rule runs_changed:
    output:
        f"{SCRATCH}/{{scale}}/covered_runs/{{name}}.changed",
    localrule: True
    shell:
        "touch {output}"


def runs_arg(scale, tags=None):
    return " ".join(str(t) for t in (planned_runs(scale) if tags is None else tags))


def fps_file(scale):
    """The scale's one-machine FPS file, where it has one: Table 1 and the claims read it."""
    path = Path(RESULTS, scale, "fps_one_machine.csv")
    return [ancient(str(path))] if path.is_file() else []


def figure4_inputs(w):
    """The first seeds' committed weights, and the test sets the samples are picked from where the
    figure is to be drawn or the sets are here; a present figure does not wait for test sets a fresh
    clone lacks (--forcerun figure4 there generates them in the job)."""
    from rgbdvs.analysis.aggregate import figure4_picks

    tags = figure4_runs(w.scale)
    sets = sorted({s for s, _, _ in figure4_picks(sorted({t.set for t in tags}))} | {t.set for t in tags})
    changed = coverage(w.scale, "figure4")
    done = Path(AGGREGATE_OUTPUTS["figure4"](w.scale)[0]).is_file() and all_committed(w.scale, tags) and not changed
    return {"runs": run_inputs(w.scale, tags), "data": scratch_inputs([data_key(w.scale, s) for s in sets], done),
            "changed": changed}


rule table1:
    input:
        runs=lambda w: run_inputs(w.scale, planned_runs(w.scale)),
        fps=lambda w: fps_file(w.scale),
        changed=lambda w: coverage(w.scale, "table1"),
    output:
        AGGREGATE_OUTPUTS["table1"]("{scale}"),
        record=covered_runs("{scale}", "table1"),
    params:
        runs=lambda w: runs_arg(w.scale),
        code=sources(*AGGREGATE_CODE),
    localrule: True
    shell:
        "{PYTHON} -m rgbdvs aggregate table1 --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD


rule figure3:
    input:
        runs=lambda w: run_inputs(w.scale, figure3_runs(w.scale)),
        changed=lambda w: coverage(w.scale, "figure3"),
    output:
        AGGREGATE_OUTPUTS["figure3"]("{scale}"),
        record=covered_runs("{scale}", "figure3"),
    params:
        runs=lambda w: runs_arg(w.scale, figure3_runs(w.scale)),
        code=sources(*AGGREGATE_CODE),
    localrule: True
    shell:
        "{PYTHON} -m rgbdvs aggregate figure3 --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD


rule figure4:
    input:
        unpack(figure4_inputs),
    output:
        AGGREGATE_OUTPUTS["figure4"]("{scale}"),
        record=covered_runs("{scale}", "figure4"),
    params:
        runs=lambda w: runs_arg(w.scale, figure4_runs(w.scale)),
        data=lambda w: " ".join(f"{s}={data_folder(w.scale, s)}" for s in SETS),
        code=sources(*AGGREGATE_CODE, *TRAIN_CODE),
        scale=lambda w: scale_settings(w.scale),
    threads: config["threads"]
    shell:
        "{PYTHON} -m rgbdvs aggregate figure4 --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} "
        "--runs {params.runs} --data {params.data} --device {config[device]}" + RECORD


rule gaps:
    input:
        runs=lambda w: run_inputs(w.scale, planned_runs(w.scale)),
        changed=lambda w: coverage(w.scale, "gaps"),
    output:
        AGGREGATE_OUTPUTS["gaps"]("{scale}"),
        record=covered_runs("{scale}", "gaps"),
    params:
        runs=lambda w: runs_arg(w.scale),
        code=sources(*AGGREGATE_CODE),
    threads: config["threads"]
    shell:
        "{PYTHON} -m rgbdvs aggregate gaps --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD


rule claims:
    input:
        runs=lambda w: run_inputs(w.scale, planned_runs(w.scale)),
        table1=ancient(AGGREGATE_OUTPUTS["table1"]("{scale}")[2]),
        fps=lambda w: fps_file(w.scale),
        changed=lambda w: coverage(w.scale, "claims"),
    output:
        AGGREGATE_OUTPUTS["claims"]("{scale}"),
        record=covered_runs("{scale}", "claims"),
    params:
        runs=lambda w: runs_arg(w.scale),
        code=sources(*AGGREGATE_CODE),
    threads: config["threads"]
    shell:
        "{PYTHON} -m rgbdvs aggregate claims --scale {wildcards.scale} --results {RESULTS}/{wildcards.scale} --runs {params.runs}" + RECORD
