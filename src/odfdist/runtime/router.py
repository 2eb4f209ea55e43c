"""``odfdist router``: a Zenoh router as a Python session in router mode.

Where a user has zenohd, ``zenohd -c services/router.json5`` does the same job and
``odfdist launch --router ENDPOINT`` uses it instead.
"""

from __future__ import annotations

import logging
import threading

from .service import install_stop_signals, setup_logging

log = logging.getLogger("odfdist")


def main(args) -> int:
    import zenoh

    from .zconfig import session_config, split_endpoints

    setup_logging("router", args.log_level)
    stop = threading.Event()
    install_stop_signals(stop)
    listen = split_endpoints(args.listen) or None
    conf = session_config("router", connect=[], listen=listen, path=args.zenoh_config)
    with zenoh.open(conf) as session:
        log.info("router %s listening on %s", session.zid(), listen or "the configured endpoints")
        while not stop.wait(0.5):
            pass
    log.info("router stopped")
    return 0
