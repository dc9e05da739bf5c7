"""``python -m jilc.bench``: the engine's throughput, compile time and memory (see
:mod:`jilc.bench.throughput`); ``python -m jilc.bench --mjx``: the MJX plant's rows
(:mod:`jilc.bench.mjx_plant`); with ``--real-arm``, the real arm's options on against
off (:mod:`jilc.bench.realarm`)."""

import sys

from .throughput import main

if __name__ == "__main__":
    if "--mjx" in sys.argv[1:]:
        from .mjx_plant import main as mjx_main

        sys.exit(mjx_main([a for a in sys.argv[1:] if a != "--mjx"]))
    if "--real-arm" in sys.argv[1:]:
        from .realarm import main as real_arm_main

        sys.exit(real_arm_main())
    sys.exit(main())
