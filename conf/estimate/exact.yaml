# A perfect model: Ahat = A, rho = 0.
radius: 0.02
mass_scale: [1.0, 1.0, 1.0]
