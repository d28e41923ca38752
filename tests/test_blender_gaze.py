"""The eyeballs follow the tracked gaze in Blender (real headless bpy, the installed extension): a
take whose gaze turns is keyed onto the template head (operators/track.py: key_take); at each keyed
frame each eyeball's pupil points where the take says (the head's gaze properties drive the
eyeballs), and the turned eyeball stays behind the lids."""

from __future__ import annotations

import importlib

import numpy as np
import pytest


def _pupil_in_head(bpy, eye, head_obj):
    """The eyeball's -Y axis (its pupil direction) in the head object's axes, drivers evaluated."""
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    m = np.array(head_obj.evaluated_get(dg).matrix_world)[:3, :3].T @ np.array(eye.evaluated_get(dg).matrix_world)[:3, :3]
    g = m @ np.array([0.0, -1.0, 0.0])
    return g / np.linalg.norm(g)


def _eyeball_in_head(bpy, eye, head_obj) -> np.ndarray:
    """(n, 3) the evaluated eyeball's vertices in the head object's coordinates."""
    dg = bpy.context.evaluated_depsgraph_get()
    M = np.linalg.inv(np.array(head_obj.evaluated_get(dg).matrix_world)) @ np.array(eye.evaluated_get(dg).matrix_world)
    return _head_co(bpy, eye) @ M[:3, :3].T + M[:3, 3]


def _head_co(bpy, obj) -> np.ndarray:
    """(n, 3) the evaluated object's vertices in its own coordinates."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def test_the_eyeballs_follow_a_keyed_gaze_and_stay_behind_the_lids(magic_mirror, installed_extension):
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.head.complete import eyeball_in_front_of_lids, lid_triangles
    from magic_mirror_addon.performance import gaze_direction
    from magic_mirror_addon.track.take import Take

    bpy = magic_mirror
    head = load_head()
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    eyes = {c.name[len(obj.name) + 1:]: c for c in obj.children}
    # five frames: straight, right + up, left + down, far right, straight
    gaze_deg = np.array([[0, 0], [-20, 8], [22, -10], [-30, 0], [0, 0]], np.float64)
    n = len(gaze_deg)
    gaze = np.radians(np.repeat(gaze_deg[:, None, :], 2, 1))
    names = list(head.expression_names)
    w = np.zeros((n, len(names)), np.float32)
    take = Take(fps=24.0, time=np.arange(n) / 24.0, rotation=np.tile(np.eye(3), (n, 1, 1)),
                translation=np.tile([0.0, 0.0, 0.6], (n, 1)), weights=w, valid=np.ones(n, bool),
                flagged=np.zeros(n, bool), residual=np.zeros(n), landmarks=np.zeros((n, 468, 2), np.float32),
                K=np.eye(3), image_size=np.array([256, 256]), expression_names=names, gaze=gaze.astype(np.float32))
    track_ops = importlib.import_module(f"{installed_extension}.operators.track")
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    track_ops.key_take(obj, take, name="Gaze", frame_start=1)
    lids = [lid_triangles(head, side) for side in (0, 1)]
    for i in range(n):
        scene.frame_set(1 + i)
        for side, tag in ((0, "Eye R"), (1, "Eye L")):
            got = _pupil_in_head(bpy, eyes[tag], obj)
            yaw = np.degrees(np.arctan2(got[0], -got[1]))
            assert yaw == pytest.approx(gaze_deg[i, 0], abs=0.5), (i, tag, got)
            want = gaze_direction(gaze_deg[i, 0], gaze_deg[i, 1])
            assert np.degrees(np.arccos(np.clip(got @ want, -1, 1))) < 1.0, (i, tag, got, want)
            # the turned eyeball stays behind the (keyed) lids
            pts = _eyeball_in_head(bpy, eyes[tag], obj)
            c = np.array(eyes[tag].location)
            front = pts[pts[:, 1] < c[1] + 0.3 * float(eyes[tag].scale[0])]
            assert eyeball_in_front_of_lids(front, _head_co(bpy, obj), lids[side]).max() <= 1e-4, (i, tag)
    scene.frame_set(2)
    assert _pupil_in_head(bpy, eyes["Eye R"], obj)[0] < -0.3  # the subject's right: -X
    scene.frame_set(3)
    assert _pupil_in_head(bpy, eyes["Eye L"], obj)[0] > 0.3
    # the eyesLookUp / eyesLookDown keys still turn the eyeballs on top of the tracked gaze
    obj.data.shape_keys.key_blocks["eyesLookDown"].value = 1.0
    assert _pupil_in_head(bpy, eyes["Eye L"], obj)[2] < np.sin(np.radians(-10.0 - 8.0))
