"""Simulated hardware behind the rig Protocols. Loaded only when a simulator is chosen."""
