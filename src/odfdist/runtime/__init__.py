"""The distributed runtime: Zenoh sessions, msgpack wire schema and the odfdist services.

The runtime imports the numerics (model, decomposition, filters); they never import it.
"""
