"""Evolution engine: evaluation, ES strategies, observation normalization, checkpoints, analysis."""
