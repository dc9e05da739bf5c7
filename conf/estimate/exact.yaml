# A perfect model, Ahat = A (rho = 0):   python -m jilc estimate=exact
radius: ${robot.radius}
mass_scale: 1.0
com_scale: 1.0
inertia_scale: null
