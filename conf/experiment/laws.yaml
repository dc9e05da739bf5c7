# @package _global_
# The learning laws side by side: the paper's three gain sets x (BEA, CO, ilc) x
# (model_based (3.2), pd) in one batch (docs/laws.md):
#   python -m jilc +experiment=laws
# The pd runs are labelled set1/pd, ...; their gains are Gamma_p on e and Gamma_d on e'.
defaults:
  - override /algorithm: all
law:
  kinds: [model_based, pd]
  gamma_p: [0.5, 5.0, 0.5]  # the diagonal of Gamma_p
  gamma_d: [0.1, 1.0, 0.1]  # the diagonal of Gamma_d
