"""The photo texture of the enrolled head, and the texture machinery below every stage that uses
it: the numpy rasterizer (``raster``), the UV atlas's texel graph and mirror texels (``atlas``),
the multi-view photo bake (``photo``), SH lighting (``sh``), sRGB (``color``), the person mask
(``segment``), and the filling of what no view saw with Poisson integration (``fill``, ``poisson``).
The caricature texture built on it is the package ``caricature_texture``."""
