"""Robot model files for qfb_drake (installed as the package ``qfb_drake.models``).

This folder holds ``package.xml`` (ROS package ``qfb_drake``) and the generated URDFs; use
``qfb_drake.robot.arms.load_arm`` to load them.  See README.md here for where every number comes from.
"""
