"""One process of the multi-process tests (tests/test_distributed.py starts two of these).

``python tests/distributed_worker.py PROCESS_ID NUM_PROCESSES PORT OUT.npz [MODE]``
joins the others on 127.0.0.1:PORT (one CPU device each), runs :data:`CASE` with
``jilc.run_ilc`` and, in process 0, saves the result's arrays to OUT.npz. MODE
``die-after-init`` / ``die-after-iteration`` makes process 1 exit abruptly there;
``raise-in-N`` gives process N alone a bad value (its run_ilc raises).
"""

from __future__ import annotations

import os
import sys

import numpy as np

CASE = dict(dt=0.05, max_iterations=4)  # N = 126 samples: small enough for two processes on 2 cores
SETS = ("set1", "set2", "set3")
ALGORITHMS = ("bea", "co", "ilc")
RUNS = 6


def case():
    """(robot, estimate, gains, algorithms, keyword arguments) of the test batch."""
    import jilc

    gains = jilc.stack_gains([jilc.paper_gains(SETS[b % 3]) for b in range(RUNS)])
    algos = [ALGORITHMS[(b // 2) % 3] for b in range(RUNS)]
    return jilc.paper_robot(), jilc.paper_estimate(), gains, algos, dict(CASE)


def arrays(res) -> dict:
    """Every array of an IlcResult, flat (the excursions as excursion_<name>)."""
    out = {k: np.asarray(getattr(res, k)) for k in (
        "iterations", "trials", "converged", "diverged", "stop_time", "cut", "stop_joint", "max_abs_error",
        "error_norm_max", "u", "q", "t", "eps", "mu", "q_min", "q_max", "disturbance_scale")}
    out.update({f"excursion_{k}": np.asarray(v) for k, v in res.excursion.items()})
    return out


def main(argv) -> None:
    pid, num, port, out = int(argv[0]), int(argv[1]), int(argv[2]), argv[3]
    mode = argv[4] if len(argv) > 4 else ""
    from jilc.engine import distributed
    from jilc.engine.parallel import set_host_devices

    set_host_devices(1)
    distributed.initialize(f"127.0.0.1:{port}", num, pid, timeout=int(os.environ.get("JILC_TEST_TIMEOUT", 30)),
                           peer_timeout=5)
    if mode == "die-after-init" and pid == 1:
        os._exit(9)
    import jilc

    robot, estimate, gains, algos, kw = case()
    progress = None
    if mode == "die-after-iteration" and pid == 1:
        def progress(k, info):
            os._exit(9)
    if mode == f"raise-in-{pid}":
        kw["dt"] = -1.0  # a bad value in this process only
    with distributed.guard():
        res = jilc.run_ilc(robot, estimate, gains, algos, progress=progress, **kw)
        if distributed.is_writer():
            np.savez(out, **arrays(res))
    distributed.finish()
    print(f"process {pid} done", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
