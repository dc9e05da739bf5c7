"""``python -m jilc.bench``: the engine's throughput, compile time and memory (see
:mod:`jilc.bench.throughput`); with ``--real-arm``, the real arm's options on against
off (:mod:`jilc.bench.realarm`)."""

import sys

from .throughput import main

if __name__ == "__main__":
    if "--real-arm" in sys.argv[1:]:
        from .realarm import main as real_arm_main

        sys.exit(real_arm_main())
    sys.exit(main())
