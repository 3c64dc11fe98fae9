"""CoM planners (AQP, FPP-SCA), contact plans, the receding-horizon MPC and the whole-body IK."""
