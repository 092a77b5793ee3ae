"""Objects: procedural set, mesh loading and repair, convex decomposition, SDF grids."""
