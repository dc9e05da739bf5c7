# @package _global_
# Which algorithms to run for every gain set: bea, co, ilc (unconstrained baseline).
algorithms: [bea, co]
