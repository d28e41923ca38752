"""The Style panel's operator ``magic_mirror.caricature_texture`` in the real, headless bpy through
the installed extension: on an enrolled head (an enrollment folder of the template head with views
rendered by the engine's rasterizer, tests/texture_helpers.py) it writes caricature_<style>.png and
adds the "<Name> Caricature" material; the photo material stays; a second run adds ".001" datablocks
and leaves the first untouched."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from texture_helpers import make_enrollment


@pytest.fixture(scope="module")
def enrollment_dir(tmp_path_factory):
    from magic_mirror_addon.head import load_head

    return make_enrollment(tmp_path_factory.mktemp("enrollments") / "Cara", load_head(), yaws=(0.0, -35.0, 35.0))


def test_caricature_material(magic_mirror, installed_extension, enrollment_dir):
    bpy = magic_mirror
    enroll_ops = importlib.import_module(f"{installed_extension}.operators.enroll")
    engine = importlib.import_module(f"{installed_extension}.magic_mirror_addon.enroll")
    obj = enroll_ops.build_head_object(engine.load_enrollment(enrollment_dir), "Cara", bpy.context)
    assert [m.name for m in obj.data.materials] == ["Cara Photo"]
    assert not bpy.ops.magic_mirror.caricature_texture.poll() or bpy.context.active_object == obj

    settings = bpy.context.scene.magic_mirror_style
    settings.style, settings.strength, settings.size = "cartoon", 0.8, "1024"
    assert bpy.ops.magic_mirror.caricature_texture() == {"FINISHED"}
    assert (enrollment_dir / "caricature_cartoon.png").is_file()
    names = [m.name for m in obj.data.materials]
    assert names == ["Cara Photo", "Cara Caricature Cartoon"]
    mat = obj.data.materials["Cara Caricature Cartoon"]
    assert node_image_name(mat) == "Cara Caricature Cartoon"
    node = mat.node_tree.nodes["Caricature"]
    assert node.image.packed_file is not None and tuple(node.image.size) == (1024, 1024)
    idx = np.zeros(len(obj.data.polygons), np.int64)
    obj.data.polygons.foreach_get("material_index", idx)
    assert (idx == 1).all()
    # the texture really is the fused views: mostly skin-and-pattern colours, not a flat fill
    px = np.array(node.image.pixels[:]).reshape(1024, 1024, 4)[..., :3]
    assert px.std(axis=(0, 1)).max() > 0.05

    cartoon_file = (enrollment_dir / "caricature_cartoon.png").read_bytes()
    settings.style = "photo"
    assert bpy.ops.magic_mirror.caricature_texture() == {"FINISHED"}
    assert [m.name for m in obj.data.materials] == ["Cara Photo", "Cara Caricature Cartoon", "Cara Caricature Photo"]
    assert obj.data.materials["Cara Caricature Cartoon"].node_tree.nodes["Caricature"].image == node.image  # untouched
    assert (enrollment_dir / "caricature_cartoon.png").read_bytes() == cartoon_file   # not overwritten
    assert (enrollment_dir / "caricature_photo.png").is_file()
    # the same style again: a third file and material, the second style's kept
    assert bpy.ops.magic_mirror.caricature_texture() == {"FINISHED"}
    assert (enrollment_dir / "caricature_photo_2.png").is_file()
    assert obj.data.materials[-1].name == "Cara Caricature Photo 2"
    assert obj.active_material == obj.data.materials[-1]
    # Bake shares the material the head shows (the last run), not the first style's
    bake_ops = importlib.import_module(f"{installed_extension}.operators.bake")
    assert bake_ops._caricature_material("Cara", enrollment_dir, obj, "t")[0] == obj.data.materials[-1]
    obj.active_material_index = 1
    assert bake_ops._caricature_material("Cara", enrollment_dir, obj, "t")[0] == obj.data.materials[1]

    # building the head again from the enrollment shows the caricature texture made before
    again = enroll_ops.build_head_object(engine.load_enrollment(enrollment_dir), "Cara", bpy.context)
    assert [m.name for m in again.data.materials] == ["Cara Photo.001", "Cara Caricature Photo 2.001"]


def test_caricature_operator_needs_an_enrolled_head(magic_mirror):
    bpy = magic_mirror
    bpy.ops.mesh.primitive_cube_add()
    assert not bpy.ops.magic_mirror.caricature_texture.poll()


def node_image_name(mat) -> str:
    return mat.node_tree.nodes["Caricature"].image.name
