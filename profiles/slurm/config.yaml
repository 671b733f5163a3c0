# A SLURM cluster:  snakemake --profile profiles/slurm converged
# (snakemake-executor-plugin-slurm). Each job is one sbatch submission with the resources its rule
# asks for: threads, mem_mb, runtime (minutes; training: 1.5x the longest committed run of its model
# at its scale) and, for training, gpu. Set the account and partition of your cluster below.
executor: slurm
jobs: 100                 # jobs queued at once
latency-wait: 60          # shared file systems show a job's files late
retries: 1
keep-incomplete: true     # the package writes atomically: a failed job leaves old or new files, never half
rerun-incomplete: true    # a preempted training job resumes from its last.pt
rerun-triggers: [mtime, params, software-env, code]  # as workflow/profiles/default: a job's changing set of inputs alone reruns nothing
default-resources:
  slurm_account: "your_account"
  slurm_partition: "your_partition"
  mem_mb: 4000
  runtime: 60
set-resources:
  train:
    slurm_partition: "your_gpu_partition"
    gpu: 1
    mem_mb: 16000
  evaluate:
    gpu: 1
# the workflow's config (config/config.yaml) for a GPU cluster; gpus > 1 trains each run through
# torchrun --nproc_per_node <gpus> (set train's gpu resource to the same number)
config: ["device=cuda", "gpus=1"]
