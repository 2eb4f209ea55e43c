"""odfdist service configurations and entry points (installed as ``odfdist_services``).

``router.json5`` is the router's Zenoh configuration and ``peer.json5`` that of every other
service; ``python -m odfdist_services.<service>`` (or ``odfdist <service>``) starts one.
"""
