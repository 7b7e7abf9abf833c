"""The host side: the bench client, one verified experiment, a bench runner with recorded
retries, pools of benches (threads, ray), the journal, the HIL evaluator, campaigns, frame logs,
``bench status`` and ``bench conformance``.

Published (loaded lazily): :class:`BenchClient`; :func:`run_campaign`, :func:`make_evaluator` and
:class:`Campaign`; :func:`scan` and :func:`format_table` (``bench status``);
:func:`run_conformance` and :class:`RuleResult` (``bench conformance``), :func:`run_xcp_conformance`
(``bench conformance --protocol xcp``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "BenchClient": "hil.host.client",
    "run_campaign": "hil.host.campaign",
    "make_evaluator": "hil.host.campaign",
    "Campaign": "hil.host.campaign",
    "scan": "hil.host.status",
    "format_table": "hil.host.status",
    "run_conformance": "hil.host.conformance",
    "RuleResult": "hil.host.conformance",
    "run_xcp_conformance": "hil.host.xcp_conformance",
}

__all__ = [
    "BenchClient",
    "Campaign",
    "RuleResult",
    "format_table",
    "make_evaluator",
    "run_campaign",
    "run_conformance",
    "run_xcp_conformance",
    "scan",
    # sub-modules
    "campaign", "can_log", "client", "conformance", "evaluator", "experiment", "journal", "keepalive", "pool",
    "ray_pool", "runner", "status", "xcp_backend", "xcp_conformance",
]

if TYPE_CHECKING:  # pragma: no cover
    from hil.host.campaign import Campaign, make_evaluator, run_campaign
    from hil.host.client import BenchClient
    from hil.host.conformance import RuleResult, run_conformance
    from hil.host.status import format_table, scan
    from hil.host.xcp_conformance import run_xcp_conformance


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
