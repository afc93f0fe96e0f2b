"""Helpers of `examples/make_synthetic_scene.py`: an exact, analytic stand-in for
an archival photo collection of a building (primitives, procedural materials,
buildings, cameras, photo rendering, COLMAP-style outputs)."""
