"""Training: the configuration model (``config``) and the trainer (``trainer``)."""
