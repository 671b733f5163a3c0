# Used by every `snakemake` run from this checkout (Snakemake's workflow-specific profile).
cores: 2
printshellcmds: true
show-failed-logs: true
# A failed job keeps its outputs: the package writes each file atomically (old or new, never half),
# and a committed table or figure then stays as git has it.
keep-incomplete: true
# an interrupted job runs again (a training resumes from its last.pt, which is no output)
rerun-incomplete: true
# No rerun for a changed set of inputs alone: a run's commit job declares its training and test
# until the run is committed, then none (a source), and an aggregate declares scratch data sets only
# where they are here. What changes an output reruns it through params (settings, source hashes),
# file times and the rule's code.
rerun-triggers: [mtime, params, software-env, code]
