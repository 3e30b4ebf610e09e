"""Collision internals: leg capsules (compiled), meshes (python-fcl), the file keys."""
