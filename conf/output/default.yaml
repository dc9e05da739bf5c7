# What the job writes and prints (defaults in jilc/app/schema.py, OutputConf):
#   output.figures            write the PNG figures
#   output.progress           progress bar over ILC iterations (false = quiet)
#   output.trajectory_every   keep every trial's positions every this many samples (0 = last trial only)
#   output.rho                compute rho of (2.4) for the report
#   output.checkpoint_every   save u_k and the histories to checkpoint.npz every this many iterations (0 = never)
#   output.checkpoint_interval  at least this many seconds between two saves (0 = every due iteration)
#   output.final_signals      write each run's last u and q (null = for batches of at most 64 runs)
