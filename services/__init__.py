"""odfdist service configurations and entry points (installed as ``odfdist_services``).

``<service>.json5`` is the Zenoh configuration of each service; ``python -m
odfdist_services.<service>`` (or ``odfdist <service>``) starts it.
"""
