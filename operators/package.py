"""A scene you can move: File > Export > Magic Mirror Package, and ``bake --package DIR``.

A package is one folder: ``<name>.blend`` (images packed into it) and ``<name>_magic_mirror/``
beside it with the Mesh Cache files its caricatures play, referenced by relative paths
(``//<name>_magic_mirror/...pc2``). Nothing points outside the folder (not the enrollment, not
the user's Blender config), so it can be copied anywhere, shared, or put on a render farm's
shared storage and rendered with ``blender -b <name>.blend -f N``; its render output path is
relative too (``//render/<name>_####``).

The folder is written under a temporary name beside DIR and renamed into place at the end, so a
failed export leaves no half-package and never touches the open scene (its modifier paths are
put back, it stays saved where it was).
"""

import shutil
from pathlib import Path

import bpy
from bpy.props import StringProperty
from bpy.types import Operator

from ..magic_mirror_addon.atomic import Outputs
from ..magic_mirror_addon.errors import MagicMirrorError

CACHE_SUFFIX = "_magic_mirror"  # <name>_magic_mirror/ beside <name>.blend holds the caches a bake wrote
_saving_copy = [False]  # True while a package's copy is saved: not a save of the user's .blend


def saving_copy() -> bool:
    return _saving_copy[0]


class PackageError(MagicMirrorError, RuntimeError):
    """The package cannot be written; the message says what to do."""


def cache_dir_name(blend_stem: str) -> str:
    """The folder beside ``<blend_stem>.blend`` that holds its Magic Mirror caches."""
    return f"{bpy.path.clean_name(blend_stem)}{CACHE_SUFFIX}"


def mesh_caches():
    """(object, modifier, absolute path) of every Mesh Cache modifier in the file."""
    for obj in bpy.data.objects:
        for mod in obj.modifiers:
            if mod.type == "MESH_CACHE" and mod.filepath:
                yield obj, mod, Path(bpy.path.abspath(mod.filepath, library=obj.library)).resolve()


def write_package(folder: Path | str, name: str | None = None, token: str | None = None) -> Path:
    """Write the open file as a self-contained package folder -> the package's .blend path.

    Refuses a non-empty DIR and a missing cache (the scene would render without its caricature)."""
    folder = Path(folder).absolute()
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise PackageError(f"{folder} exists and is not an empty folder: choose a new folder for the package")
    with Outputs(token) as outs:
        blend = stage_package(outs.add(folder), name)
        outs.commit()
    return folder / blend.name


def stage_package(stage: Path, name: str | None = None) -> Path:
    """Write the package into the new folder ``stage`` (the caller renames it into place) -> its .blend.

    The open file is left as it was: its Mesh Cache paths are put back after the copy is saved."""
    name = bpy.path.clean_name(name or Path(bpy.data.filepath).stem or "scene")
    caches = list(mesh_caches())
    missing = [str(p) for _, _, p in caches if not p.is_file()]
    if missing:
        raise PackageError(f"the Mesh Cache file {missing[0]} is missing: bake the caricature again, then package")
    stage.mkdir(parents=True)
    cache_dir = stage / cache_dir_name(name)
    restore = []
    try:
        copied: dict[Path, str] = {}
        for obj, mod, src in caches:
            if src not in copied:
                cache_dir.mkdir(exist_ok=True)
                dst = cache_dir / src.name
                n = 1
                while dst.exists():  # two caches of one name from different folders
                    dst, n = cache_dir / f"{src.stem}-{n}{src.suffix}", n + 1
                shutil.copy2(src, dst)
                copied[src] = f"//{cache_dir.name}/{dst.name}"
            restore.append((mod, mod.filepath))
            mod.filepath = copied[src]
        for image in bpy.data.images:  # textures inside the .blend (Enroll packs its own already)
            if image.source == "FILE" and image.packed_file is None and image.filepath:
                if not Path(bpy.path.abspath(image.filepath)).is_file():
                    raise PackageError(f'the image "{image.name}" ({image.filepath}) is missing: '
                                       "find it or remove it, then package")
                image.pack()
        scene = bpy.context.scene
        old_output = scene.render.filepath
        scene.render.filepath = f"//render/{name}_"
        blend = stage / f"{name}.blend"
        _saving_copy[0] = True
        try:
            bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True, compress=True, relative_remap=False)
        finally:
            _saving_copy[0] = False
            scene.render.filepath = old_output
    finally:
        for mod, path in restore:
            mod.filepath = path
    return blend


class MAGIC_MIRROR_OT_export_package(Operator):
    """Write this scene as a self-contained folder (the .blend, its caricature caches, textures packed) to move, share or render on a farm"""

    bl_idname = "magic_mirror.export_package"
    bl_label = "Export Magic Mirror Package"
    bl_options = {"REGISTER"}

    directory: StringProperty(subtype="DIR_PATH", description="a new or empty folder for the package")
    filter_folder: bpy.props.BoolProperty(default=True, options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.directory:
            self.report({"ERROR"}, "Choose a new or empty folder for the package")
            return {"CANCELLED"}
        folder = Path(bpy.path.abspath(self.directory))
        if folder.is_dir() and any(folder.iterdir()):  # a folder picked in the browser: a new one inside it
            folder = folder / f"{bpy.path.clean_name(Path(bpy.data.filepath).stem or 'scene')} package"
        try:
            blend = write_package(folder)
        except (MagicMirrorError, OSError) as exc:
            self.report({"ERROR"}, f"The package was not written: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote the package {blend.parent} (open {blend.name}; render it anywhere)")
        return {"FINISHED"}


def _menu(self, context):
    self.layout.operator(MAGIC_MIRROR_OT_export_package.bl_idname, text="Magic Mirror Package (folder)")


classes = (MAGIC_MIRROR_OT_export_package,)


def register() -> None:
    bpy.types.TOPBAR_MT_file_export.append(_menu)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(_menu)
