# A disturbance of per-joint sums of sinusoids, eta_i(t) = offsets_i + sum_m amplitudes_im sin(frequencies_im t + phases_im),
# times disturbance.scale, entering at disturbance.placement (as eta of (3.7)):
#   python -m jilc disturbance=sines disturbance.amplitudes=[1,0.5,0.2] disturbance.frequencies=3.0
# Shapes as reference.amplitudes; a number is the same on every joint. The defaults
# (jilc.model.references.PAPER_ETA3_SINES) put eta_3 of (3.7), 0.5 (1 - cos 2t), on every joint.
kind: sines
