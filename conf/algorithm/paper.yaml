# @package _global_
# The paper's algorithms for every gain set: algorithms = [bea, co] (the schema's default).
# Any of bea, co, ilc (the unconstrained baseline): algorithms=[co,ilc]; all three: algorithm=all
