"""Hardware-in-the-loop: the CAN bench protocol, the bench side and the host side.

* :mod:`hil.protocol` - ``PROTOCOL.md`` and ``bench.dbc``: codec, parameter sets, the int16
  record, the upload, sessions, links, the one bus opener, the DBC with absolute ids.
* :mod:`hil.config` - bench settings and the IDENT config hash, the emulator config, the
  ``[hil]`` table of campaign configs.
* :mod:`hil.bench` - the bench state machine, the emulated valve bench, ``bench serve``.
* :mod:`hil.host` - client, experiments, runners, pools, journal, the HIL evaluator, campaigns.
* :mod:`hil.errors` - the package's exception tree.

The closed-loop simulation that the emulator runs is :mod:`tuning.sim` (imported directly).

Published (loaded lazily, so ``import hil`` loads neither python-can nor ray): :func:`run_campaign`
(``mptsc bench tune``), :func:`make_evaluator` (a campaign's benches as a tuning evaluator),
:class:`Campaign`, :class:`BenchClient`, :func:`open_bus` and :class:`HilError`. Each sub-package
publishes its own names the same way (``from hil.protocol import BenchParams``).
"""

from __future__ import annotations

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "run_campaign": "hil.host.campaign",
    "make_evaluator": "hil.host.campaign",
    "Campaign": "hil.host.campaign",
    "BenchClient": "hil.host.client",
    "open_bus": "hil.protocol.bus",
    "HilError": "hil.errors",
}

__all__ = [
    "BenchClient",
    "Campaign",
    "HilError",
    "make_evaluator",
    "open_bus",
    "run_campaign",
    # sub-packages and modules
    "bench", "config", "errors", "host", "protocol",
]


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
