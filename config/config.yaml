# The workflow's settings (workflow/Snakefile). Each scale's own settings (sizes, epochs, seeds,
# the class-mean arms) live once, in rgbdvs/scales.py, which the workflow reads.
results: results   # results/<scale>/: what the report cites (committed runs, tables, figures)
scratch: runs      # runs/<scale>/: data sets, full checkpoints, evaluations (not committed)
device: cpu        # cpu or cuda
# A dataset in the authors' layout (their CARLA release: TrSet, Tr1, ...) to train and test on
# instead of the synthetic sets, with folders of its own for its results and scratch, e.g.
#   --config data_root=path/to/dataset results=results_carla scratch=runs_carla
data_root: null
# The precision asked for per scale (a scale's own wins: W-Net trains in fp32 at converged,
# every run of the darker-night scales too); the committed runs were made with these.
precision:
  converged: bf16
  default: fp32
# torch threads of every job: the committed numbers were computed with 2 (a float sum's order
# depends on the thread count), so this is pinned rather than left to Snakemake's default of 1.
threads: 2
gpus: 0            # GPUs of a training job; more than 1 trains through torchrun (DistributedDataParallel)
# What each scale's target rule builds (outputs of workflow/rules/aggregates.smk). medium keeps no
# weights, so its Figure 4 is not rebuilt; ci and medium have no claims and no sweep. The sweep's
# outputs are made for each set that has the runs they read (workflow/rules/sweep.smk).
targets:
  ci: [table1, figure3, figure4]
  medium: [table1, figure3, gaps]
  default: [table1, figure3, figure4, gaps, claims, ablation, sweep, sweep_arms, sweep_ablation,
            sweep_class_ablation, dark_pair]
# Seeds per scale that replace the scale's, keyed by model or by "<set>/<model>",
# e.g. {ci: {A0: [0, 1], A1: [0, 1]}}.
seeds: {}
