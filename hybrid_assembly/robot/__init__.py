"""Layer 1, robot and controller maths: pose maths (spatial), the UR3e (ur3e), IK, the parallel
position/force controller, the fail-safe, Table I's action spaces and the reward's terms. Pure
``jnp``; imports nothing of the task or above."""
