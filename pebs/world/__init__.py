"""The world the game is played in, without the game: no torch, and of pebs only the atomic
file writes of :mod:`pebs.io` (a stdlib-only leaf).

- :mod:`~pebs.world.geometry`: exact float64 predicates on a simple polygon W (inside,
  line of sight, wall hits) and the SPEC pixel convention.
- :mod:`~pebs.world.raster`: bit-packed rasters (visibility, passable links, growth).
- :mod:`~pebs.world.motion`: the holonomic step a player takes towards a target point.
- :mod:`~pebs.world.polygons`: the seeded random polygons and their files.
- :mod:`~pebs.world.floorplans`: floor plans imported as polygons (Table IV's maps).
- :mod:`~pebs.world.geodesic`: triangulations, shortest paths and geodesic distances in W.
- :mod:`~pebs.world.navigation`: walking along shortest paths, the per-polygon cache.

Coordinates are the unit square; polygons are ``(V, 2)`` float64 CCW vertex rings (SPEC §1).
The env (:mod:`pebs.envs`), the scripted players (:mod:`pebs.baselines`) and the tools build on it.
"""
