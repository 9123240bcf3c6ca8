"""Other renderers of the same scene and model, for comparison: a plain numpy rasterizer and OpenGL."""
