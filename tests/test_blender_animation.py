"""The version-aware keyframe helper (operators/animation.py) on the real bpy: new Actions in their
own slot (4.4+) or legacy F-curves (4.2), bulk keys, reading them back, and what Blender evaluates."""

from __future__ import annotations

import importlib

import numpy as np
import pytest


@pytest.fixture
def anim(magic_mirror, installed_extension):
    return importlib.import_module(f"{installed_extension}.operators.animation")


def _frames(n=50):
    return np.arange(1, n + 1, dtype=np.float32)


def test_transform_keys_evaluate_and_read_back(magic_mirror, anim):
    bpy = magic_mirror
    obj = bpy.data.objects.new("Head", None)
    bpy.context.scene.collection.objects.link(obj)
    f = _frames()
    rng = np.random.default_rng(0)
    loc = rng.normal(size=(len(f), 3)).astype(np.float32)
    q = rng.normal(size=(len(f), 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    action = anim.new_action(obj, "Head Track")
    assert obj.animation_data.action == action
    if anim.SLOTTED:
        assert obj.animation_data.action_slot is not None
        assert obj.animation_data.action_slot.target_id_type == "OBJECT"
    curves = anim.key_transform(obj, f, location=loc, rotation_quaternion=q)
    assert len(curves) == 7 and len(anim.fcurves(obj)) == 7
    assert obj.rotation_mode == "QUATERNION"
    for c in range(3):
        frames, values = anim.read_keys(obj, "location", c)
        np.testing.assert_array_equal(frames, f)
        np.testing.assert_allclose(values, loc[:, c], atol=1e-6)
    for i in (0, 17, 49):
        bpy.context.scene.frame_set(int(f[i]))
        np.testing.assert_allclose(np.array(obj.location), loc[i], atol=1e-5)
        np.testing.assert_allclose(np.array(obj.rotation_quaternion), q[i], atol=1e-5)
    # linear between keys
    fc = anim.find_fcurve(obj, "location", 0)
    assert fc.evaluate(1.5) == pytest.approx(0.5 * (loc[0, 0] + loc[1, 0]), abs=1e-5)
    # writing again replaces the keys instead of doubling them
    anim.key_transform(obj, f[:10], location=loc[:10] * 2)
    frames, values = anim.read_keys(obj, "location", 1)
    assert len(frames) == 10 and values[3] == pytest.approx(2 * loc[3, 1], abs=1e-6)


def test_shape_key_keys_and_the_users_action_is_kept(magic_mirror, anim):
    bpy = magic_mirror
    mesh = bpy.data.meshes.new("m")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("Face", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    names = ["jawOpen", 'odd "name"']
    for n in names:
        obj.shape_key_add(name=n, from_mix=False).value = 0.0
    key = mesh.shape_keys
    users = anim.new_action(key, "User Action")  # stands for an Action the artist made
    users.use_fake_user = False
    f = _frames(20)
    w = np.linspace(0, 1, 2 * len(f), dtype=np.float32).reshape(len(f), 2)
    mine = anim.new_action(key, "User Action")
    assert mine.name == "User Action.001" and users.name == "User Action"
    assert users.use_fake_user  # displaced, kept in the file
    curves = anim.key_shape_keys(key, f, w, names)
    assert [c.data_path for c in curves] == [anim.shape_key_path(n) for n in names]
    if anim.SLOTTED:
        assert key.animation_data.action_slot.target_id_type == "KEY"
    bpy.context.scene.frame_set(7)
    assert key.key_blocks["jawOpen"].value == pytest.approx(w[6, 0], abs=1e-5)
    assert key.key_blocks['odd "name"'].value == pytest.approx(w[6, 1], abs=1e-5)
    with pytest.raises(ValueError, match="no shape keys"):
        anim.key_shape_keys(key, f, w, ["jawOpen", "missing"])
    with pytest.raises(ValueError, match="new_action"):
        anim.key_values(bpy.data.objects.new("Empty", None), "location", f, np.zeros((len(f), 3)))
