# An in-process grid of gains, run as ONE vmapped batch:
#   python -m jilc grid=kp_lp            (32 x 32 x [bea, co] = 2048 runs)
# Every run uses the `base` gain set with gains x and y replaced by
# value * identity; the result is a heat-map of iterations per algorithm.
enabled: true
x: {name: Kp, start: 40.0, stop: 200.0, num: 32}
y: {name: Lp, start: 20.0, stop: 160.0, num: 32}
