"""From strips to material: sheet layout, export, G-code, the GRBL streamer and station I/O."""
