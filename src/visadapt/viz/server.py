"""A meshcat server that listens on 127.0.0.1 only (meshcat's own launcher binds its web
server to every interface: ``tornado``'s ``listen(port)`` without an address).

:func:`start_server` runs meshcat's server module in a subprocess whose tornado ``listen`` is
given the address; :func:`stop_server` kills it and closes its pipes.
"""

from __future__ import annotations

import re
import subprocess
import sys

from ..errors import InputError, VisadaptError

_SERVER = r"""
import sys
import tornado.web
_host = sys.argv[1]
_listen = tornado.web.Application.listen
def listen(self, port, address=None, **kw):
    return _listen(self, port, address=_host, **kw)
tornado.web.Application.listen = listen
sys.argv = sys.argv[:1]
from meshcat.servers.zmqserver import main
main()
"""


def start_server(host: str = "127.0.0.1"):
    """Start a meshcat server whose web server listens on ``host`` only (its ZMQ socket,
    used by this process, on 127.0.0.1).

    Returns:
        (process, zmq_url). The caller stops the process.
    """
    if not isinstance(host, str) or not re.fullmatch(r"[A-Za-z0-9.:-]{1,255}", host):
        raise InputError(f"--meshcat-host must be an address such as 127.0.0.1, got {host[:60]!r}"
                         if isinstance(host, str) else f"meshcat host must be a string, got {host!r}")
    proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER, host], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    line = ""
    while not line.startswith("zmq_url="):
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if not line and proc.poll() is not None:
            err = proc.stderr.read().decode("utf-8", "replace").strip().splitlines()
            raise VisadaptError("the meshcat server exited at start-up"
                                + (f": {err[-1]}" if err else ""))
    return proc, line.split("=", 1)[1]  # the ZMQ socket itself is always on 127.0.0.1


def stop_server(proc) -> None:
    """Kill a server started by :func:`start_server` (None: nothing to do)."""
    if proc is not None:
        proc.kill()
        proc.wait()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
