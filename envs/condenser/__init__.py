"""Condenser assembly (paper Sec. V-D, Task 2): a UR3e assembles a circuit breaker's condenser
into its housing, hooking it under a lip and dropping its locating pin into a floor slot."""

from hybrid_assembly.envs.condenser.scene import CondenserScene

__all__ = ["CondenserScene"]
