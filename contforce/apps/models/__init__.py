"""The built-in model entries of the registry, one module per model."""

from .planar import planar_entry as planar_entry
from .spatial import spatial_entry as spatial_entry
