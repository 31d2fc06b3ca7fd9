"""The station: devices, capture, coordination and the operator console."""
