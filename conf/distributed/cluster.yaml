# One batch over the devices of several processes (multi-process JAX, jilc/engine/distributed.py).
# Start the same command in every process. Under SLURM (srun) or Open MPI (mpirun) the
# coordinator, the process count and each process's id come from the environment:
#   srun -n 4 python -m jilc distributed=cluster hydra.run.dir=runs/big
# Elsewhere give them, e.g. two processes on one machine:
#   python -m jilc distributed=cluster distributed.coordinator=127.0.0.1:12345 \
#       distributed.num_processes=2 distributed.process_id=0 hydra.run.dir=runs/two &
#   python -m jilc distributed=cluster distributed.coordinator=127.0.0.1:12345 \
#       distributed.num_processes=2 distributed.process_id=1 hydra.run.dir=runs/two
# Process 0 writes the run directory; the others write nothing.
enabled: true
