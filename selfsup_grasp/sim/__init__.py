"""The PyBullet world: scenes, objects, the gripper, rendering, and the one grasp path."""
