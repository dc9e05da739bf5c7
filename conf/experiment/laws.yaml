# @package _global_
# The learning laws side by side (docs/laws.md#the-comparison), in one batch:
#   python -m jilc +experiment=laws
# the paper's three gain sets x (BEA, CO, ilc) x ten laws (model-based (3.2), P, D, PD,
# gradient, norm-optimal, and four of them with the Q filter) x the encoder's noise
# (sigma = 0 and 1e-4 rad), 180 runs, with each run's certificate. The runs of another
# law than (3.2) are labelled set1/p, set1/pd+Q, ...; the noise axis adds sensor_sigma=...
defaults:
  - override /algorithm: all
sim:
  dt: 0.01  # N = 628: the coarse grid of docs/laws.md
ilc:
  max_iterations: 30
law:
  kinds:
    - model_based
    - {kind: pd, label: p, gamma_d: null}  # P-type: Gamma_d = 0
    - {kind: pd, label: d, gamma_p: null}  # D-type: Gamma_p = 0
    - pd
    - gradient
    - norm_optimal
    - {kind: model_based, label: model_based+Q, q_cutoff: 5.0}
    - {kind: pd, label: pd+Q, q_cutoff: 5.0}
    - {kind: gradient, label: gradient+Q, q_cutoff: 5.0}
    - {kind: norm_optimal, label: norm_optimal+Q, q_cutoff: 5.0}
  gamma_p: [0.5, 5.0, 0.5]  # the diagonal of Gamma_p
  gamma_d: [0.1, 1.0, 0.1]  # the diagonal of Gamma_d
  beta: 0.1  # the gradient law's step (1.0 diverges for sets 1 and 3 on this grid)
  weight_r: 0.01  # the norm-optimal law's weight on ||du||^2
  cg_tol: 1.0e-6
  cg_maxiter: 10  # each CG step is one J v and one J^T w: the preset's cost (cg_residual per trial in summary.json)
arm:
  sensor: encoder  # positions only; the update's rates by Savitzky-Golay, for every run
  cross:
    sensor_sigma: [0.0, 1.0e-4]  # [rad] without and with the encoder's noise
output:
  certify: true
  certify_iterations: 30  # Lanczos steps: each is one J v and one J^T w (and a CG for the norm-optimal runs)
