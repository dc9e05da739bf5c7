# The ILC settings, defaults from jilc.run_ilc:
#   ilc.eps (0.3)             BEA hypercylinder radius
#   ilc.mu (0.005)            accuracy goal on max_j |e_i(t_j)|, every joint (3.6)
#   ilc.max_iterations (100)  trials per run at most
#   ilc.bounds (null)         CO box {q_min: [...], q_max: [...]}; null = max_t |q_d,i| + eps
#   ilc.divergence_guard (1e4) |q_i| or |q'_i| above this (or non-finite) = diverged
