"""The game: polygons, exact geometry, rasters, the batched TorchRL env and its transforms."""
