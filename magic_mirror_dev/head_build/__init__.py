"""Rebuild of ``models/head/head.npz`` from the anny wheel (``tools/rebuild_head.py`` drives it).

anny_source (reading the wheel), template (cutting the head), targets, identity (the identity
space), expressions (46 from the Face Units), groups (vertex groups), uv (the atlas), build (the
whole template), renders (Blender renders of the head and the detector's landmarks on them) and
heldout (the held-out evaluation behind ``bench head``).
"""
