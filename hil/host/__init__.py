"""The host side: the bench client, one verified experiment, a bench runner with recorded
retries, pools of benches (threads, ray), the journal, the HIL evaluator, campaigns, frame logs
and ``bench status``.
"""

__all__ = [
    "campaign", "can_log", "client", "evaluator", "experiment", "journal", "pool", "ray_pool", "runner", "status",
]
