"""One module per console command; each defines ``register(subparsers)``. See ``rig.cli``."""
