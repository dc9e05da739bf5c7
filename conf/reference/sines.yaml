# Per-joint sums of sinusoids, q_d,i(t) = offsets_i + sum_m amplitudes_im sin(frequencies_im t + phases_im):
#   python -m jilc reference=sines reference.amplitudes=[[4],[2],[0.8]] reference.frequencies=1.0
# amplitudes [rad]: n lists of m (or a list of n: one sine per joint); frequencies [rad/s] and
# phases [rad]: a number or that shape; offsets [rad]: a number or a list of n. The defaults
# (jilc.model.references.PAPER_SINES) are (3.3) written as sines. The default CO box is
# max_t |q_d,i| + ilc.co_margin (or the URDF's joint limits, see ilc.co_box).
kind: sines
