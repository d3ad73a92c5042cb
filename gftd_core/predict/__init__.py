"""Prediction on top of the sampler: the predictor (agent frames, temperatures, Jacobian modes),
sample selection, constant-velocity baselines and plotting."""
