"""mcwalk: dynamically balanced multi-contact locomotion for a Romeo-scale humanoid.

Implements Perrin, Lau, Padois, "Effective Generation of Dynamically Balanced Locomotion
with Multiple Non-coplanar Contacts": the AQP (Section 3) and FPP-SCA (Section 4) CoM
planners, run as a receding-horizon MPC, tracked by a whole-body IK in a MuJoCo closed loop.

The subpackages are ``mcwalk.controller`` (planners, contact plans, MPC, IK),
``mcwalk.models`` (the humanoid and scene builders) and ``mcwalk.sim`` (closed loop,
recording, CLI).
"""

__version__ = "0.1.0"
