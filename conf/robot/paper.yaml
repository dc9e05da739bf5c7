# The paper's arm (Table 1) with homogeneous cylindrical links, jilc.paper_robot's defaults:
#   robot.radius (DEFAULT_RADIUS, an assumption), robot.masses (PAPER_MASSES, Table 1),
#   robot.gravity, robot.viscous and robot.coulomb (a number or a list of n; none by default).
