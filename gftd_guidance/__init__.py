"""Built-in guidance terms, condition operators, noise models and corruptions.

Registered through the ``gftd`` entry-point group exactly like a third-party
plugin; ``gftd_core`` never imports this package.
"""
