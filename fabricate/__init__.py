"""From strips to material: sheet layout, export, G-code, the cut streaming, and the device drivers
(:mod:`fabricate.drivers`: the GRBL controller, the station I/O, the camera and the projector)."""
