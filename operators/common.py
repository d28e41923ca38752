"""What the operators share: the custom properties that tie a head object to its enrollment, the
images they load from an enrollment folder, and the image-textured material they make."""

from pathlib import Path

import bpy

from ..magic_mirror_addon.errors import EnrollmentError

ENROLLMENT_PROPERTY = "magic_mirror_enrollment"  # on the head object: the enrollment folder (absolute)
SUBJECT_PROPERTY = "magic_mirror_subject"


def load_image(path: Path, name: str):
    """A new, packed image datablock ``name`` from ``path`` (an enrollment's texture)."""
    if not Path(path).is_file():
        raise EnrollmentError(f"{path} is missing: the enrollment folder is incomplete, enroll again")
    try:
        image = bpy.data.images.load(str(path), check_existing=False)  # always a new datablock
    except RuntimeError as exc:  # Blender cannot read the file
        raise EnrollmentError(f"{path} cannot be read ({exc}): the enrollment folder is damaged, enroll again") from exc
    image.name = name  # Blender appends .001... if the name is taken: never replaces one
    try:
        if image.size[0] == 0:  # Blender decodes lazily: an undecodable file has no size
            raise RuntimeError("not an image Blender can decode")
        image.pack()  # the .blend keeps the texture even if the enrollment folder moves
    except RuntimeError as exc:
        bpy.data.images.remove(image)
        raise EnrollmentError(f"{path} cannot be read ({exc}): the enrollment folder is damaged, enroll again") from exc
    return image


def textured_material(name: str, image, node_name: str, roughness: float, spare: dict | None = None):
    """A new Principled material ``name`` whose base colour is ``image`` (a texture node named
    ``node_name``) through the "UVMap" UVs; ``spare`` (node name -> image): more texture nodes on
    the same UVs, not connected (ready to swap in)."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x; 5.0 materials always have a node tree
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is None:
        bsdf = nodes.new("ShaderNodeBsdfPrincipled")
        out = next((n for n in nodes if n.type == "OUTPUT_MATERIAL"), None) or nodes.new("ShaderNodeOutputMaterial")
        links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    bsdf.inputs["Roughness"].default_value = roughness
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = "UVMap"
    uv.location = (-700, 300)
    tex = nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = node_name
    tex.image = image
    tex.location = (-450, 300)
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    for k, (spare_name, spare_image) in enumerate((spare or {}).items()):
        node = nodes.new("ShaderNodeTexImage")
        node.name = node.label = spare_name
        node.image = spare_image
        node.location = (-450, -300 * k)
        links.new(uv.outputs["UV"], node.inputs["Vector"])
    return mat
