"""The floor below everything: configs, angles, camera geometry, grasp frames, the gripper spec, random streams, shipped files; numpy only."""
