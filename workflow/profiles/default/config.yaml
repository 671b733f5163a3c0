# Used by every `snakemake` run from this checkout (Snakemake's workflow-specific profile).
cores: 2
printshellcmds: true
show-failed-logs: true
# A failed job keeps its outputs: the package writes each file atomically (old or new, never half),
# and a committed table or figure then stays as git has it.
keep-incomplete: true
# an interrupted job runs again (a training resumes from its last.pt, which is no output)
rerun-incomplete: true
