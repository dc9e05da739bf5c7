# Process-parallel sweeps on this machine: joblib's launcher (hydra-joblib-launcher),
#   python -m jilc -m +sweeps=gain_grid hydra/launcher=processes [hydra.launcher.n_jobs=4]
# n_jobs jobs at a time, each in a fresh loky worker process (spawned, never forked
# after JAX started). Each job sets up its worker before JAX starts its backend
# (jilc.app.cli.setup_worker): T = cores // n_jobs threads for XLA (T host devices,
# Eigen single-threaded: XLA_FLAGS), OpenMP, MKL and OpenBLAS, and JILC_HOST_DEVICES=T,
# so n_jobs x T does not oversubscribe the cores.
defaults:
  - joblib
  - _self_

n_jobs: 2
backend: loky
