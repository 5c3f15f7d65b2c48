"""The arm: the shipped models and vendor descriptions loaded into a MultibodyPlant, their
meshes, start joint positions, and the hand's kinematics (plant, zero-reference, free hand)."""
