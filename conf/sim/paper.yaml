# Sample grid and integrator: N = round(T / dt) samples, `substeps` RK4 steps each.
# The paper integrates with RK4 at 1e-5 (`sim.dt=1e-5`); 1e-3 is the default here.
dt: 1.0e-3
substeps: 1
T: 6.283185307179586   # trial duration 2 pi (3.3)
dtype: float64         # or float32: half the memory, ~1e-7 relative rounding (see README)
