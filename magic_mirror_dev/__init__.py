"""Development-only code of Magic Mirror: benchmarks, the MediaPipe oracle, synthetic subjects
rendered by Blender and the sources that rebuild ``models/head/``.

It lives beside the engine (``magic_mirror_addon``) in the project checkout and is left out of the
Blender extension zip; the engine never imports it, except ``bench``, which dispatches here when
this package is importable.

    bench/<stage>.py   one ``bench STAGE`` each (see bench/__init__.py for how a stage registers)
    oracle.py          MediaPipe itself, run in a side venv, as the landmark oracle
    subjects.py        synthetic enrollment subjects rendered by Blender (tools/blender_render.py)
    head_build/        the head rebuild from the anny wheel: mesh cut, UVs, groups, identity space,
                       expressions, Blender renders of the head and the held-out evaluation
"""
