"""Layer 4, the trajectory level: demonstrations (format, generation), Algorithm 1's
relabeling, the skill MLP, hierarchical execution, and the frameworks table with
:class:`~hybrid_assembly.imitation.guidance.GuidedEnv` that sets the tracking target."""
