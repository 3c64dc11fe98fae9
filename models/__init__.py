"""The Romeo-scale humanoid (MJCF generated from example-robot-data), its Pinocchio twin, scene builders."""
