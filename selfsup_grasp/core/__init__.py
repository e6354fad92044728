"""The floor below everything, numpy only: configs, angles, camera geometry, grasp frames,
the gripper spec, random streams, shipped files."""
