"""The ``gftd`` command line: ``app`` (the typer application, its global options and the registries
carried on the typer context) mounts ``data``, ``eval``, ``sample`` and ``train``."""
