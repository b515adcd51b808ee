"""The robot's surroundings: obstacles, their shapes and how they move.

- :mod:`~contiplan.scene.obstacles`: spheres and the :class:`Scene` with its clearance.
- :mod:`~contiplan.scene.shapes`: capsules, boxes, tubes, meshes and point clouds.
- :mod:`~contiplan.scene.shape_files`: meshes and point clouds read from files.
- :mod:`~contiplan.scene.obstacle_motion`: an obstacle's position over time.
- :mod:`~contiplan.scene.examples`: example geometry made by code (vessel, shelf).
"""
