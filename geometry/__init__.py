"""Meshes as (V, F) numpy arrays and the conformal core. Imports nothing of rig, fabricate or sim."""
