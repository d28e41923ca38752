"""The Blender layer of Magic Mirror: properties, operators and the "Magic Mirror" sidebar tab.

Thin on purpose: each operator turns Blender data into engine inputs, calls the engine
(``from ..magic_mirror_addon...``, never maths here) and writes the results back as Blender data.

Each submodule in SUBMODULES exposes ``classes`` (registered in order, unregistered in reverse) and,
optionally, ``register()`` / ``unregister()`` hooks for anything else (a Scene pointer, a menu entry);
the hook runs after its classes are registered and before they are unregistered.

Workflow steps (``panels.WORKFLOW``: ``magic_mirror.enroll``, ``magic_mirror.track``,
``magic_mirror.bake_caricature``) that no submodule provides yet are registered as disabled
placeholders whose tooltip says the step lands in a later release. A module that defines an
operator with one of those idnames replaces the placeholder: add the module to SUBMODULES, done.

Modules that declare bpy properties as class annotations must not use
``from __future__ import annotations``: Blender reads those annotations as objects at registration.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

import bpy

# To add a tool: append its module name (one line). Order: properties first, panels last.
SUBMODULES = [
    "properties",
    "detect_face",
    "enroll",
    "track",
    "caricature_texture",
    "template_head",
    "panels",
    "bake",  # after panels: its panel is a sub-panel of the Workflow panel
    "export",
    "package",
]

_registered: list[type] = []  # classes registered by register(), for unregister()
_hooked: list[ModuleType] = []  # submodules whose register() hook ran


def _load(name: str) -> ModuleType:
    full = f"{__name__}.{name}"
    if full in sys.modules:  # re-enabling in the same session (e.g. Reload Scripts): pick up edits
        return importlib.reload(sys.modules[full])
    return importlib.import_module(f".{name}", __name__)


def register() -> None:
    try:
        modules = [_load(name) for name in SUBMODULES]
        panels = next(m for m in modules if m.__name__.endswith(".panels"))
        for module in modules:
            for cls in getattr(module, "classes", ()):
                bpy.utils.register_class(cls)
                _registered.append(cls)
            if hasattr(module, "register"):
                module.register()
                _hooked.append(module)
        provided = {getattr(cls, "bl_idname", None) for cls in _registered}
        for cls in panels.placeholder_operators(exclude=provided):
            bpy.utils.register_class(cls)
            _registered.append(cls)
    except Exception:
        unregister()  # leave Blender as it was, then let Blender show the error
        raise


def unregister() -> None:
    while _hooked:
        _hooked.pop().unregister()
    while _registered:
        cls = _registered.pop()
        if getattr(cls, "is_registered", True):
            bpy.utils.unregister_class(cls)
