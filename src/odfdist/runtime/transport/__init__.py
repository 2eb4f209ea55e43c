"""The transport and its integrity: key expressions (keys), the wire protocol (wire: the seal,
the message schemas, frames, bundles, the envelope), a key per link (linkkeys), TLS and access
control (security), Zenoh configurations (zconfig), a service's session, inbox and sending
(service), ROS 2 topics in and out (rostopic, attitudeout), the benchmark's step trace.

It imports nothing from the services or the run (tests/test_architecture.py)."""
