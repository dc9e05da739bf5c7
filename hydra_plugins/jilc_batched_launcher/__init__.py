"""jilc's batching Hydra launcher, ``hydra/launcher=batched``: a multirun's jobs whose
static config agrees run as ONE vmapped engine call, and every job's directory is
written as the basic launcher writes it (same files, sweep_summary.csv, resume and
failed jobs). See docs/scaling-out.md, "The batching launcher"."""
