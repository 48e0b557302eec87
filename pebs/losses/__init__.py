"""Objectives: the belief image loss and per-player SAC / baseline losses."""
