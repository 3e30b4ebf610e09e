"""Internals of :mod:`hexview.workspace`: exact line sets, tilt rays, marching tetrahedra and
voxel sampling."""
