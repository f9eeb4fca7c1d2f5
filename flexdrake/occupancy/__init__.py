"""What the scanners saw: known free, occupied and unknown space.

The stage between the environment and the collision world. The environment keeps each scan's
rays (its points and its station); :func:`flexdrake.world.build_world` makes the map from
them:

* :mod:`.map` — :class:`~.map.OccupancyMap` (OctoMap's ray insertion and log-odds) and its
  dense :class:`~.voxels.VoxelGrid` of states (unknown, free, occupied);
* :mod:`.voxels` — the grid and its states;
* :mod:`.raymarch` — marching the rays of no-return directions through the grid;
* :mod:`.visibility` — the stations' range images: space seen through is free;
* :mod:`.coverage` — where a next station would reveal the unknown space of a region.

The unknown voxels become an obstacle of the collision world through a distance field of
their own (:func:`flexdrake.world.unknown.unknown_field`).
"""
