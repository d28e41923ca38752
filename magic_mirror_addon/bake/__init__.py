"""Bake: a tracked performance -> the caricature animation (paper "3D Style Translation" applied
per frame, with its "Temporal Smoothing"), as an editable rig plus an exact corrective.

Modules: ``rig`` (the caricature's 47 shape keys, the streamed exact frames, the corrective and how
far the rig alone is from the exact result), ``pc2`` (the Point Cache 2 files Blender's Mesh Cache
modifier reads). The ``bake`` command (headless Blender) is ``magic_mirror_addon/headless.py``.
"""
