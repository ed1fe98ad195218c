# The gripper sphere's radius in metres, the one place it is set: the synthetic world and the Bridge labeller
# store it as meta.gripper_radius (curate.yaml), and sample.py draws the gripper with it, as in the training data
# (sample.yaml). Both name this file in their defaults lists; md3d.utils.registry.gripper_radius() reads it for
# the library's own defaults.
gripper_radius: 0.03
