"""Listening TCP sockets from Linux ``/proc/net/tcp*``, by socket inode.

A socket's inode identifies it for its whole life and is not reused by the next socket, so
"the server's socket is gone" is checked on the inode, never on the port: under ``pytest -n``
another worker's Meshcat server may bind the same port as soon as it is free.
"""

from __future__ import annotations


def listening(port: int) -> dict[str, str]:
    """``{inode: local address (hex)}`` of the sockets listening on ``port``."""
    found = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as fh:
                lines = fh.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            addr, p = parts[1].split(":")
            if int(p, 16) == port and parts[3] == "0A":  # 0A: TCP_LISTEN
                found[parts[9]] = addr
    return found
