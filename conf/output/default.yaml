figures: true           # write the PNG figures
progress: true          # progress bar over ILC iterations (false = quiet)
trajectory_every: 20    # keep every trial's positions every this many samples (0 = last trial only)
rho: true               # compute rho of (2.4) for the report
checkpoint_every: 1     # save u_k and the histories to checkpoint.npz every this many iterations (0 = never)
