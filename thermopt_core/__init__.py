"""thermopt: the shortest robot-cell cycle whose stabilised motor temperatures stay under T_max.

The science, importable without any web dependency: robot model, paths and path dynamics,
thermal model and identification, profile generators, simulated cell, optimisers, CLI.
"""

__version__ = "0.1.0"
