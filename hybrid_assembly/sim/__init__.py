"""Layer 3, running the task (``hybrid_assembly.envs``, layer 2): the one rollout loop, the
scripted insertions, env info and plots, the steps/s benchmark."""
