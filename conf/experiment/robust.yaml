# @package _global_
# BEA, CO and plain ILC on a real arm (docs/robust.md): the paper's three gain sets x
# (BEA, CO, ilc) x encoder noise sigma in {0, 1e-4, 1e-3} rad x torque limit {none,
# binding} x trial-varying disturbance {off, on}, in one batch of 108 runs:
#   python -m jilc +experiment=robust
# Every run measures positions only (an encoder; sigma 0: exact positions), its
# learning update's q', q'' from a Savitzky-Golay fit of the trial's samples. The
# runs of a batch share the seed: the same draws, so the algorithms meet the same noise.
defaults:
  - override /algorithm: all
arm:
  sensor: encoder  # the update's rates by a Savitzky-Golay fit (arm.derivative) of degree 3
  savgol_window: 101  # samples: 0.1 s at dt = 1e-3
  cross:
    sensor_sigma: [0.0, 1.0e-4, 1.0e-3]
    torque_limit:
      - {label: none, torque_limit: null}
      - {label: binding, torque_limit: [1.0, 4.0, 1.0]}  # [N m]: binds from the first trial (docs/robust.md)
    disturbance:
      - {label: "off"}
      # eta's amplitude +-20 % per trial, a 5 Hz band of noise torque of std 0.05 N m,
      # 1 mrad reset errors
      - {label: "on", eta_amplitude_sigma: 0.2, noise_torque_sigma: 0.05, noise_torque_cutoff: 5.0,
         initial_error_sigma: 1.0e-3}
