"""``odfdist router``: a Zenoh router as a Python session in router mode.

Where a user has zenohd, ``zenohd -c services/router.json5`` does the same job and
``odfdist launch --router ENDPOINT`` uses it instead.
"""

from __future__ import annotations

import logging

from ..transport.service import open_service
from ..transport.options import ServiceOptions

log = logging.getLogger("odfdist")


def main(options: ServiceOptions, listen: list[str]) -> int:
    """Serve until SIGTERM or SIGINT; ``listen``: endpoints (empty: the configuration's)."""
    with open_service("router", options, listen=listen or None) as (session, stop):
        log.info("router %s listening on %s", session.zid(), listen or "the configured endpoints")
        while not stop.wait(0.5):
            pass
    log.info("router stopped")
    return 0
