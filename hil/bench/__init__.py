"""The bench side: the protocol state machine (:mod:`.endpoint`), the emulated valve bench
(:mod:`.emulator`, :mod:`.linear_engine`) and ``mptsc bench serve`` (:mod:`.serve`).
"""

__all__ = ["emulator", "endpoint", "serve"]
