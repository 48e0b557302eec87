"""Scripted players (RLS, greedy, rash, static, random) and learned players from checkpoints.

Importing the package registers the scripted players and stores their Hydra schemas.
"""
from pebs.baselines import evaders, pursuers  # noqa: F401  (register the scripted players)
