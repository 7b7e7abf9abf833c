"""The shipped configs: this folder is the package ``mptsc.configs`` of an installed mptsc
(``pyproject.toml``: ``package-dir``), read through ``importlib.resources`` by
:mod:`mptsc.shipped_configs`. This file makes it a regular package, which an editable install
needs (setuptools' editable finder maps a remapped namespace package to nothing)."""

__all__: list[str] = []
