"""The XCP on CAN identifiers of a bench and its EPK: one rule for the C bench's generated
configuration, the A2L export and the host.

A bench answers mptsc-bench-1.0 on its window ``base_id .. base_id + 0x1F`` (PROTOCOL.md);
its XCP slave listens on ``master = 0x600 + 2 * (base_id // 0x20)`` and answers on
``slave = master + 1`` (standard 11-bit ids; benches on one bus have distinct windows and so
distinct XCP ids). Ids inside the bench's own window are a configuration error.
"""

from __future__ import annotations

from mptsc.errors import ConfigError

#: first XCP master id (bench window 0); two ids per window index
XCP_CAN_ID_BASE = 0x600
#: the PROTOCOL.md window of a bench [ids]
WINDOW = 0x20


def check_xcp_can_ids(base_id: int, master_id: int, slave_id: int) -> None:
    """Raise :class:`mptsc.errors.ConfigError` if the XCP ids are not two distinct 11-bit ids
    outside the bench's window ``base_id .. base_id + 0x1F``."""
    for name, cid in (("master", master_id), ("slave", slave_id)):
        if not 0 <= cid <= 0x7FF:
            raise ConfigError(f"XCP {name} id 0x{cid:X} is not an 11-bit CAN id")
        if base_id <= cid < base_id + WINDOW:
            raise ConfigError(f"XCP {name} id 0x{cid:03X} lies in the bench's PROTOCOL.md window "
                                 f"0x{base_id:03X}..0x{base_id + WINDOW - 1:03X}")
    if master_id == slave_id:
        raise ConfigError(f"XCP master and slave id are both 0x{master_id:03X}")


def xcp_can_ids(base_id: int) -> tuple[int, int]:
    """(master -> slave id, slave -> master id) of the bench at *base_id*, checked."""
    master = XCP_CAN_ID_BASE + 2 * (base_id // WINDOW)
    check_xcp_can_ids(base_id, master, master + 1)
    return master, master + 1


def xcp_epk(config_hash: int) -> str:
    """The EPK (ASCII) of a bench build: ``MPTSC-`` and the IDENT config hash as 8 hex digits
    (the C bench forms the same from its compiled-in hash)."""
    return f"MPTSC-{config_hash & 0xFFFFFFFF:08X}"


def xcp_macros(base_id: int) -> dict[str, str]:
    """The ``BCFG_XCP_*`` macros of ``bench_config.h``."""
    master, slave = xcp_can_ids(base_id)
    return {"BCFG_XCP_CAN_MASTER_ID": f"0x{master:03X}u", "BCFG_XCP_CAN_SLAVE_ID": f"0x{slave:03X}u"}
