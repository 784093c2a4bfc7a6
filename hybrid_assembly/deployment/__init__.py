"""Layer 6, deployment: policy bundles (what training hands over) and the CPU deployment
wrapper that runs them on a robot at its real rates."""
