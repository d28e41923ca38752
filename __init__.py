"""Magic Mirror, the Blender extension's root package.

Installed, this directory is the package ``bl_ext.<repo>.magic_mirror``; it holds the engine
(``magic_mirror_addon``, no bpy), the Blender layer (``operators``) and the bundled ``models``.

This file imports nothing at module level on purpose: pytest imports it (as a plain module) while
collecting the repository's tests, and that must neither import bpy nor fail on the relative import.
"""

from __future__ import annotations

import importlib
import sys


def _operators():
    """The ``operators`` subpackage, reloaded when Blender re-enables the add-on in one session."""
    name = f"{__name__}.operators"
    if name in sys.modules:
        return importlib.reload(sys.modules[name])
    return importlib.import_module(".operators", __name__)


def register() -> None:
    _operators().register()


def unregister() -> None:
    module = sys.modules.get(f"{__name__}.operators")
    if module is not None:
        module.unregister()
