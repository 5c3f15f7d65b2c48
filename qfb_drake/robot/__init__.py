"""The arm: the shipped models and vendor descriptions loaded into a MultibodyPlant (packages,
xacro, confined file access, structural checks, the plant surgery, one chain walk), their
meshes, start joint positions, the hand's kinematics (plant, zero-reference, free hand) and
``qfb arms``' description of any model file."""
