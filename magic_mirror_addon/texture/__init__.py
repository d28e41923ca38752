"""Textures of the enrolled head: SH lighting (``sh``), the multi-view photo bake (``photo``) and
the numpy rasterizer both use (``raster``)."""
