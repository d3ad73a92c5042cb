"""Evaluation: the joint metrics (``metrics``) and the evaluation loop over windows (``evaluation``)."""
