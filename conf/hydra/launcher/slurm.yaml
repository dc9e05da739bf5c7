# SLURM sweeps: submitit's launcher (pip install 'jilc[slurm]'), one SLURM job per Hydra job,
#   python -m jilc -m +sweeps=gain_grid hydra/launcher=slurm hydra.launcher.partition=NAME
# The `setup` lines run in each sbatch script before the job starts Python: one JAX
# host device per allocated core, float64 is the app's own. The job's runs are one
# vmapped engine call, as without a launcher; a SLURM job array holds the sweep.
defaults:
  - submitit_slurm
  - _self_

timeout_min: 60
cpus_per_task: 8
mem_gb: 16
tasks_per_node: 1
nodes: 1
setup:
  - export JILC_HOST_DEVICES=$SLURM_CPUS_PER_TASK
  - export XLA_FLAGS="$XLA_FLAGS --xla_force_host_platform_device_count=$SLURM_CPUS_PER_TASK"
  - export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
