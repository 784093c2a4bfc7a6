"""Layer 5, force learning: SAC, the replay ring, the policy object, the trainer, run folders,
sweeps, loggers, Brax's trainers on the env and the training benchmark."""
