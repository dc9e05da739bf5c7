eps: 0.3                # BEA hypercylinder radius
mu: 0.005               # accuracy goal on max_j |e_i(t_j)|, every joint (3.6)
max_iterations: 100     # trials per run at most
# CO box [Q_min, Q_max]; null = SPEC's default Q_max_i = max_t |q_d,i| + eps = (4.3, 2.3, 1.1)
bounds: null            # or {q_min: [...], q_max: [...]}
divergence_guard: 1.0e4 # |q_i| or |q'_i| above this (or non-finite) = diverged
