# @package _global_
# BEA, CO and the unconstrained ILC baseline for every gain set:  python -m jilc algorithm=all
algorithms: [bea, co, ilc]
