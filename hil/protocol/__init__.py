"""The CAN bench protocol (``PROTOCOL.md``, ``bench.dbc`` beside this file): codec, parameter
sets, the int16 record, the selective-repeat upload, sessions, links, the one bus opener and the DBC
with absolute ids (``dbc_export``).
"""

__all__ = ["bus", "codec", "dbc_export", "link", "params", "record", "session", "upload"]
