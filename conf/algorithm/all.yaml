# @package _global_
algorithms: [bea, co, ilc]
