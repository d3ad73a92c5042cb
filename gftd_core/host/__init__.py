"""The host: what runs a plugin and samples with it, readable end to end (docs/architecture.md).

``schedule`` (the DDPM noise schedule), ``denoiser`` (the denoiser contract), ``guidance`` (the
guidance contract: :class:`~gftd_core.host.guidance.Problem`, ``StepContext``, ``Term``),
``sampler`` (Algorithm 1), ``registry`` and ``hookspecs`` (the plugin seams), ``loading``
(plugins discovered through entry points and files), ``spec`` (the ``name:key=value`` grammar)
and ``errors``. The host imports nothing outside itself.
"""
