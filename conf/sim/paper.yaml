# Sample grid and integrator (defaults from jilc.run_ilc): N = round(T / dt) samples,
# `substeps` RK4 steps each. The paper integrates with RK4 at 1e-5 (sim.dt=1e-5);
# 1e-3 is the default here. Keys: sim.dt, sim.substeps, sim.T (2 pi, (3.3)),
# sim.dtype (float64, or float32: half the memory, ~1e-7 relative rounding; see docs/performance.md).
