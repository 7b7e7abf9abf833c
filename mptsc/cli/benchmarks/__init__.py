"""Benchmark targets of ``mptsc benchmark``: one module each (``add_arguments``, ``run``)."""
