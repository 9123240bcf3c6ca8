"""rasterkern: a CPU software rasterizer with the classic local reflection model."""

__version__ = "0.1.0"
