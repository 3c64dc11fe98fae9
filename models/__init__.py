"""The Romeo-scale humanoid: MJCF generated from example-robot-data, scenes, Pinocchio twin."""
