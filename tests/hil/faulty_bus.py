"""Seeded fault injection for CAN frames: drop, duplicate, swap, bit flips.

:class:`FaultInjector` works on message lists (pure); :class:`FaultyBus` wraps
any ``can.BusABC`` and applies an injector to sent and/or received frames.
Bit flips hit the data bytes only, modelling corruption that slipped past the
CAN CRC (much harsher than a real bus).
"""

from __future__ import annotations

import copy
import random
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import can


@dataclass
class FaultCounts:
    """What the injector did."""

    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    swapped: int = 0
    flipped: int = 0


@dataclass
class FaultInjector:
    """Seeded faults; probabilities per frame (defaults: 1 %, 0.5 %, 0.5 %, 0.1 %)."""

    seed: int = 0
    p_drop: float = 0.01
    p_dup: float = 0.005
    p_swap: float = 0.005
    p_flip: float = 0.001
    counts: FaultCounts = field(default_factory=FaultCounts)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._held: can.Message | None = None

    def _flip(self, msg: can.Message) -> can.Message:
        out = copy.copy(msg)
        data = bytearray(msg.data)
        if data:
            bit = self._rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << (bit % 8)
            self.counts.flipped += 1
        out.data = data
        return out

    def apply(self, msg: can.Message) -> list[can.Message]:
        """Frames that come out of the channel when *msg* goes in (maybe none)."""
        self.counts.passed += 1
        rng = self._rng
        if rng.random() < self.p_drop:
            self.counts.dropped += 1
            return self.flush()
        if rng.random() < self.p_flip:
            msg = self._flip(msg)
        out = [msg]
        if rng.random() < self.p_dup:
            self.counts.duplicated += 1
            out.append(copy.copy(msg))
        if self._held is not None:
            out.append(self._held)  # the held frame comes after its successor: swap
            self._held = None
        elif rng.random() < self.p_swap:
            self.counts.swapped += 1
            self._held = out.pop(0)
        return out

    def apply_all(self, msgs: list[can.Message]) -> list[can.Message]:
        """Apply to a list of frames in order."""
        out: list[can.Message] = []
        for m in msgs:
            out.extend(self.apply(m))
        return out

    def flush(self) -> list[can.Message]:
        """Release a frame held back for a swap."""
        held, self._held = self._held, None
        return [held] if held is not None else []


class FaultyBus(can.BusABC):
    """A bus wrapper injecting faults into sent (*on_send*) and/or received
    (*on_recv*) frames of *inner*. Shutting it down shuts down *inner*."""

    def __init__(
        self, inner: can.BusABC, injector: FaultInjector, *, on_send: bool = True,
        on_recv: bool = False, **kwargs: Any,
    ) -> None:
        self.inner = inner
        self.injector = injector
        self.on_send = on_send
        self.on_recv = on_recv
        self._rxq: deque[can.Message] = deque()
        self.channel_info = f"faulty({inner.channel_info})"
        super().__init__(channel=None, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        for m in self.injector.apply(msg) if self.on_send else [msg]:
            self.inner.send(m, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while not self._rxq:
            msg = self.inner.recv(timeout)
            if msg is None:
                self._rxq.extend(self.injector.flush() if self.on_recv else [])
                break
            self._rxq.extend(self.injector.apply(msg) if self.on_recv else [msg])
        return (self._rxq.popleft() if self._rxq else None), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()
