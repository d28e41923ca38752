"""Render meshes with Blender (bpy as a module, Cycles on the CPU) in a subprocess.

Run as ``.venv/bin/python tools/blender_render.py JOB.npz``; the engine never imports bpy, it calls
``render_views(...)`` here, which writes the job, runs this file in a child process and reads the
PNGs back.

Job (npz) keys:
  vertices (V, 3) or (N, V, 3) float (metres, Blender axes; one shape per view if 3-D)
  triangles (T, 3) int
  uv (U, 2) + triangle_uv (T, 3) + texture (H, W, 3) uint8: optional photo texture
    (or (N, H, W, 3): one texture per view)
  K (N, 3, 3), R (N, 3, 3), t (N, 3), width (N,), height (N,): cameras as in magic_mirror_addon/camera.py
  outputs (N,) str: PNG paths
  samples, threads, seed: Cycles settings (fixed seed and threads: reproducible)
  cavity_centers (N, 3) optional: a dark sphere (the mouth cavity) per view; cavity_radius float
  eyeball_centers (N, 2, 3) + eyeball_radius (2,) optional: eyeballs (white, brown iris, black pupil,
    looking toward -Y) behind the eye holes, so the detector sees eyes rather than two dark holes
  eyeball_rotation (N, 2, 3, 3) optional: each eyeball's rotation about its centre per view (a gaze;
    absent: both look straight ahead, -Y)
  base_color (3,) optional linear RGB of the untextured skin
The look (skin colour, three area lights, grey world, eyeballs, a dark mouth cavity) is one the
landmark detector finds a face in on every view and expression of the fit set (540 of 540 renders).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# Identifies the rendered look (materials, lights, eyeballs, cavity); render caches key on it, so bump
# it whenever a change alters pixels (it started as the hash of the version that introduced eyeballs).
LOOK_VERSION = "55a90ad4982d"
SKIN = (0.80, 0.55, 0.45)
BACKFACE = (0.03, 0.01, 0.01)
CAVITY_RADIUS = 0.035
SCLERA = (0.75, 0.72, 0.70)
IRIS = (0.09, 0.05, 0.03)
PUPIL = (0.004, 0.004, 0.004)
IRIS_COS, PUPIL_COS = 0.915, 0.99  # iris / pupil edges as cosines of the angle from the gaze axis
# area lights (location, power W, size m), head-centred world frame; the face looks toward -Y
LIGHTS = (((0.45, -0.85, 0.35), 14.0, 0.5), ((-0.6, -0.6, 0.1), 5.0, 0.5), ((0.0, 0.5, 0.6), 4.0, 0.5))
WORLD_GREY = 0.25


# ----------------------------------------------------------------------------- engine side (no bpy)
def render_views(vertices: np.ndarray, triangles: np.ndarray, cameras: list, out_dir: Path | str | None = None,
                 *, uv: np.ndarray | None = None, triangle_uv: np.ndarray | None = None,
                 texture: np.ndarray | None = None, samples: int = 16, threads: int = 2, seed: int = 0,
                 cavity_centers: np.ndarray | None = None, cavity_radius: float = CAVITY_RADIUS,
                 eyeball_centers: np.ndarray | None = None, eyeball_radius: np.ndarray | None = None,
                 eyeball_rotation: np.ndarray | None = None, nice: int = 10, names: list[str] | None = None, read: bool = True,
                 timeout: float | None = None) -> list[np.ndarray] | list[Path]:
    """Render one image per camera (``magic_mirror_addon.camera.Camera``); returns RGB uint8 arrays
    (or the PNG paths with ``read=False``). ``vertices`` may be (N, V, 3): one shape per view."""
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="mm_render_")
        out_dir = tmp.name
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = names or [f"view_{i:03d}.png" for i in range(len(cameras))]
    outputs = [str(out_dir / n) for n in names]
    job = {
        "vertices": np.asarray(vertices, np.float32),
        "triangles": np.asarray(triangles, np.int32),
        "K": np.stack([c.K for c in cameras]).astype(np.float64),
        "R": np.stack([c.R for c in cameras]).astype(np.float64),
        "t": np.stack([c.t for c in cameras]).astype(np.float64),
        "width": np.array([c.width for c in cameras], np.int32),
        "height": np.array([c.height for c in cameras], np.int32),
        "outputs": np.array(outputs),
        "samples": np.int32(samples), "threads": np.int32(threads), "seed": np.int32(seed),
        "cavity_radius": np.float32(cavity_radius),
    }
    if cavity_centers is not None:
        job["cavity_centers"] = np.asarray(cavity_centers, np.float32).reshape(len(cameras), 3)
    if eyeball_centers is not None:
        job["eyeball_centers"] = np.asarray(eyeball_centers, np.float32).reshape(len(cameras), 2, 3)
        job["eyeball_radius"] = np.asarray(eyeball_radius, np.float32).reshape(2)
        if eyeball_rotation is not None:
            job["eyeball_rotation"] = np.asarray(eyeball_rotation, np.float64).reshape(len(cameras), 2, 3, 3)
    if texture is not None:
        if uv is None or triangle_uv is None:
            raise ValueError("a texture needs uv and triangle_uv")
        job.update(uv=np.asarray(uv, np.float32), triangle_uv=np.asarray(triangle_uv, np.int32),
                   texture=np.asarray(texture, np.uint8))
    # a job file of its own: several renders may share an output folder at once
    fd, job_name = tempfile.mkstemp(prefix="job_", suffix=".npz", dir=out_dir)
    os.close(fd)
    job_path = Path(job_name)
    np.savez(job_path, **job)
    env = dict(os.environ)
    env.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="mm_blender_user_"))
    cmd = [sys.executable, str(Path(__file__).resolve()), str(job_path)]
    if nice:
        cmd = ["nice", "-n", str(nice)] + cmd
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    finally:
        job_path.unlink(missing_ok=True)
    if proc.returncode != 0 or not all(Path(o).is_file() for o in outputs):
        raise RuntimeError(f"blender_render failed (rc {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    if not read:
        return [Path(o) for o in outputs]
    from PIL import Image

    images = [np.asarray(Image.open(o).convert("RGB")) for o in outputs]
    if tmp is not None:
        tmp.cleanup()
    return images


# ----------------------------------------------------------------------------- Blender side
def _camera_matrix_world(R: np.ndarray, t: np.ndarray):
    """OpenCV world->camera (R, t) -> Blender camera object matrix (camera looks down its -Z, +Y up)."""
    from mathutils import Matrix

    cam_to_world = R.T @ np.diag([1.0, -1.0, -1.0])
    center = -R.T @ t
    M = np.eye(4)
    M[:3, :3] = cam_to_world
    M[:3, 3] = center
    return Matrix(M.tolist())


def _set_intrinsics(cam, K: np.ndarray, width: int, height: int) -> None:
    if abs(K[0, 0] - K[1, 1]) > 1e-6 * K[0, 0]:
        raise ValueError("only square pixels (fx == fy) are supported")
    cam.sensor_fit = "HORIZONTAL" if width >= height else "VERTICAL"
    cam.sensor_width = cam.sensor_height = 36.0
    size = max(width, height)
    cam.lens = K[0, 0] * 36.0 / size
    # OpenCV pixel centres sit on integers, Blender's at +0.5; shifts are in units of the larger side
    # and move the frustum (a frustum shifted right shows the scene moved left: cx grows -> shift_x < 0)
    cam.shift_x = -(K[0, 2] + 0.5 - width / 2.0) / size
    cam.shift_y = (K[1, 2] + 0.5 - height / 2.0) / size
    cam.clip_start, cam.clip_end = 0.01, 100.0


def _skin_material(bpy, texture_image):
    mat = bpy.data.materials.new("mm_skin")
    mat.use_nodes = True
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    bsdf = nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.5
    if texture_image is not None:
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = texture_image
        tex.interpolation = "Linear"
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (*SKIN, 1.0)
    dark = nodes.new("ShaderNodeBsdfDiffuse")
    dark.inputs["Color"].default_value = (*BACKFACE, 1.0)
    geom = nodes.new("ShaderNodeNewGeometry")
    mix = nodes.new("ShaderNodeMixShader")
    out = nodes["Material Output"]
    links.new(geom.outputs["Backfacing"], mix.inputs["Fac"])
    links.new(bsdf.outputs["BSDF"], mix.inputs[1])
    links.new(dark.outputs["BSDF"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return mat


def _dark_material(bpy):
    mat = bpy.data.materials.new("mm_cavity")
    mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*BACKFACE, 1.0)
    mat.node_tree.nodes["Principled BSDF"].inputs["Roughness"].default_value = 1.0
    return mat


def _eye_material(bpy):
    """Sclera, iris and pupil from the angle to the eyeball's -Y axis (object space, unit sphere)."""
    mat = bpy.data.materials.new("mm_eye")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.25
    coords = nodes.new("ShaderNodeTexCoord")
    sep = nodes.new("ShaderNodeSeparateXYZ")
    neg = nodes.new("ShaderNodeMath")
    neg.operation = "MULTIPLY"
    neg.inputs[1].default_value = -1.0
    ramp = nodes.new("ShaderNodeValToRGB")
    cr = ramp.color_ramp
    cr.interpolation = "LINEAR"
    cr.elements[0].position, cr.elements[0].color = 0.0, (*SCLERA, 1.0)
    cr.elements[1].position, cr.elements[1].color = IRIS_COS - 0.004, (*SCLERA, 1.0)
    for pos, col in ((IRIS_COS, IRIS), (PUPIL_COS - 0.002, IRIS), (PUPIL_COS, PUPIL)):
        e = cr.elements.new(pos)
        e.color = (*col, 1.0)
    links.new(coords.outputs["Object"], sep.inputs["Vector"])
    links.new(sep.outputs["Y"], neg.inputs[0])
    links.new(neg.outputs["Value"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _image_from_array(bpy, rgb: np.ndarray):
    h, w = rgb.shape[:2]
    img = bpy.data.images.new("mm_texture", width=w, height=h, alpha=False, float_buffer=False)
    img.colorspace_settings.name = "sRGB"  # before the pixels: changing it reloads (blanks) a generated image
    _set_pixels(img, rgb)
    return img


def _set_pixels(img, rgb: np.ndarray) -> None:
    h, w = rgb.shape[:2]
    rgba = np.concatenate([rgb[::-1].astype(np.float32) / 255.0, np.ones((h, w, 1), np.float32)], 2)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    img.update()


def run_job(job_path: str) -> None:
    import bpy

    with np.load(job_path, allow_pickle=False) as z:
        job = {k: z[k] for k in z.files}
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    verts = job["vertices"].astype(np.float64)
    per_view = verts.ndim == 3
    v0 = verts[0] if per_view else verts
    tris = job["triangles"]

    mesh = bpy.data.meshes.new("mm_mesh")
    mesh.from_pydata(v0.tolist(), [], tris.tolist())
    mesh.validate(clean_customdata=False)
    mesh.update()
    for p in mesh.polygons:
        p.use_smooth = True
    texture_image = None
    if "texture" in job:
        uvl = mesh.uv_layers.new(name="UVMap")
        uvs = job["uv"][job["triangle_uv"]].reshape(-1, 2)  # loops are in triangle-corner order
        uvl.data.foreach_set("uv", uvs.astype(np.float32).ravel())
        tex = job["texture"]
        texture_image = _image_from_array(bpy, tex[0] if tex.ndim == 4 else tex)
    obj = bpy.data.objects.new("mm_subject", mesh)
    scene.collection.objects.link(obj)
    obj.data.materials.append(_skin_material(bpy, texture_image))

    cavity = None
    if "cavity_centers" in job:
        bm = bpy.data.meshes.new("mm_cavity")
        import bmesh

        b = bmesh.new()
        bmesh.ops.create_uvsphere(b, u_segments=24, v_segments=12, radius=float(job["cavity_radius"]))
        b.to_mesh(bm)
        b.free()
        cavity = bpy.data.objects.new("mm_cavity", bm)
        cavity.data.materials.append(_dark_material(bpy))
        scene.collection.objects.link(cavity)

    eyeballs = []
    if "eyeball_centers" in job:
        import bmesh

        em = bpy.data.meshes.new("mm_eyeball")
        b = bmesh.new()
        bmesh.ops.create_uvsphere(b, u_segments=32, v_segments=16, radius=1.0)
        b.to_mesh(em)
        b.free()
        for p in em.polygons:
            p.use_smooth = True
        em.materials.append(_eye_material(bpy))
        for k in range(2):
            eo = bpy.data.objects.new(f"mm_eyeball{k}", em)
            eo.scale = (float(job["eyeball_radius"][k]),) * 3
            scene.collection.objects.link(eo)
            eyeballs.append(eo)

    for i, (loc, power, size) in enumerate(LIGHTS):
        ld = bpy.data.lights.new(f"mm_light{i}", type="AREA")
        ld.energy, ld.size = power, size
        lo = bpy.data.objects.new(f"mm_light{i}", ld)
        lo.location = loc
        direction = -np.asarray(loc, float)
        lo.rotation_euler = _track_rotation(direction)
        scene.collection.objects.link(lo)

    world = bpy.data.worlds.new("mm_world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (WORLD_GREY, WORLD_GREY, WORLD_GREY, 1.0)
    scene.world = world

    cam_data = bpy.data.cameras.new("mm_camera")
    cam = bpy.data.objects.new("mm_camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam

    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(job["samples"])
    cy.use_adaptive_sampling = False
    cy.use_denoising = True
    try:
        cy.denoiser = "OPENIMAGEDENOISE"
    except TypeError:
        pass
    cy.seed = int(job["seed"])
    scene.render.threads_mode = "FIXED"
    scene.render.threads = int(job["threads"])
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False

    for i, out in enumerate(job["outputs"]):
        if per_view and i > 0:
            mesh.vertices.foreach_set("co", verts[i].astype(np.float32).ravel())
            mesh.update()
        if texture_image is not None and job["texture"].ndim == 4 and i > 0:
            _set_pixels(texture_image, job["texture"][i])
        if cavity is not None:
            cavity.location = tuple(float(x) for x in job["cavity_centers"][i])
        for k, eo in enumerate(eyeballs):
            eo.location = tuple(float(x) for x in job["eyeball_centers"][i, k])
            if "eyeball_rotation" in job:
                from mathutils import Matrix

                eo.rotation_mode = "QUATERNION"
                eo.rotation_quaternion = Matrix(job["eyeball_rotation"][i, k].tolist()).to_quaternion()
        w, h = int(job["width"][i]), int(job["height"][i])
        scene.render.resolution_x, scene.render.resolution_y = w, h
        _set_intrinsics(cam_data, job["K"][i], w, h)
        cam.matrix_world = _camera_matrix_world(job["R"][i], job["t"][i])
        tmp = str(out) + ".part.png"  # written whole, then renamed: readers never see half a file
        scene.render.filepath = tmp
        bpy.ops.render.render(write_still=True)
        os.replace(tmp, str(out))
        print(f"rendered {out}", flush=True)


def _track_rotation(direction: np.ndarray):
    """Euler rotation pointing an object's -Z along ``direction`` (Y up-ish)."""
    from mathutils import Vector

    return Vector(direction.tolist()).to_track_quat("-Z", "Y").to_euler()


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    run_job(sys.argv[1])
