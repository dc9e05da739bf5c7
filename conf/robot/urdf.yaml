# A revolute serial chain from a URDF (docs/model.md#10-references-and-disturbances-from-config):
#   python -m jilc robot=urdf robot.path=my_arm.urdf robot.tip=tool_link reference=sines ...
# robot.path: a URDF file, or robot.name: a robot of example-robot-data (ur5, panda;
# pip install -e '.[robots]'); robot.base (null: the root link) and robot.tip (null: the leaf
# of the chain) the chain's ends; joints below the tip are locked at zero and move with it.
# The URDF's inertials are the robot; the estimate is the same chain with link i's mass, COM
# and inertia x estimate.{mass,com,inertia}_scale[i]; the URDF's joint limits are the default
# CO box (ilc.co_box). robot.gravity is in the base link's frame; robot.viscous and
# robot.coulomb add to the URDF's <dynamics>. Alone, robot=urdf is the UR5 up to its forearm:
# the paper's kinematic structure (a vertical axis, then two parallel ones) with the wrist
# locked, n = 3, so that the paper's gain sets and reference apply; the six joints of the UR5:
# +experiment=ur5_sines.
kind: urdf
name: ur5
tip: forearm_link
