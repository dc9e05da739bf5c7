# The paper's arm (Table 1); the table gives no inertias: homogeneous cylinders (SPEC 1).
radius: 0.02            # [m] link radius r > 0 (assumption)
masses: [0.15, 0.5, 0.35]   # [kg] Table 1
gravity: [0.0, 0.0, -9.81]  # [m/s^2]
viscous: [0.0, 0.0, 0.0]    # [N m s/rad] viscous friction (assumption: none)
coulomb: [0.0, 0.0, 0.0]    # [N m] dry friction (assumption: none)
