"""Keyframes through one API on every Blender the extension supports (4.2 LTS .. 5.0).

Blender 4.4 made Actions "slotted": an Action holds slots (one per animated ID), layers and
keyframe strips, and each (strip, slot) pair owns a channelbag with the F-curves; 5.0 removed the
4.2-era ``Action.fcurves``. This module hides the difference:

    action = new_action(obj, "Anna Track")                # a new Action, assigned (in its own slot)
    key_values(obj, "location", frames, xyz)              # (F,) frames, (F, 3) values, in bulk
    key_transform(obj, frames, location=t, rotation_quaternion=q)
    key_shape_keys(obj.data.shape_keys, frames, weights, names)   # "key_blocks[\"name\"].value"
    frames, values = read_keys(obj, "location", index=0)

Keys are written in bulk (``keyframe_points.add`` + ``foreach_set``), so thousands of frames take
milliseconds. A new Action never replaces one of the user's: Blender names it uniquely (".001"),
and an Action it displaces from the ID keeps a fake user so saving the file does not drop it.
"""

from __future__ import annotations

from collections.abc import Sequence

import bpy
import numpy as np

# Blender 4.4+: slotted Actions (slots, layers, keyframe strips, channelbags)
SLOTTED = hasattr(bpy.types, "ActionSlot")

# FCurve keyframe interpolation as stored (the RNA enum's values; foreach_set takes the ints)
INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


def new_action(id_data, name: str) -> bpy.types.Action:
    """Create a new Action named ``name`` (or "name.001"...) and assign it to ``id_data`` (an
    Object, a shape-key datablock ``bpy.types.Key``, ...); on 4.4+ in a new slot for that ID."""
    action = bpy.data.actions.new(name)
    anim = id_data.animation_data or id_data.animation_data_create()
    old = anim.action
    if old is not None and old.users <= 1 and not old.use_fake_user:
        old.use_fake_user = True  # the user's Action stays in the file
    anim.action = action
    if SLOTTED:
        slot = action.slots.new(id_type=id_data.id_type, name=id_data.name)
        anim.action_slot = slot
    return action


def _assigned(id_data) -> tuple:
    anim = id_data.animation_data
    if anim is None or anim.action is None:
        raise ValueError(f"{id_data.name} has no Action: call new_action({id_data.name!r}, ...) first")
    return anim.action, (anim.action_slot if SLOTTED else None)


def _channelbag(action, slot, create: bool):
    """The channelbag of ``slot`` in the Action's first keyframe strip (made on demand)."""
    if not action.layers:
        if not create:
            return None
        action.layers.new("Layer")
    layer = action.layers[0]
    if not layer.strips:
        if not create:
            return None
        layer.strips.new(type="KEYFRAME")
    strip = layer.strips[0]
    bag = strip.channelbag(slot, ensure=create)
    return bag


def fcurves(id_data) -> list:
    """The F-curves animating ``id_data`` through its assigned Action (and slot); [] if none."""
    anim = id_data.animation_data
    if anim is None or anim.action is None:
        return []
    action = anim.action
    if not SLOTTED:
        return list(action.fcurves)
    if anim.action_slot is None:
        return []
    bag = _channelbag(action, anim.action_slot, create=False)
    return [] if bag is None else list(bag.fcurves)


def find_fcurve(id_data, data_path: str, index: int = 0):
    """The F-curve of ``data_path[index]`` on ``id_data``'s assigned Action, or None."""
    for fc in fcurves(id_data):
        if fc.data_path == data_path and fc.array_index == index:
            return fc
    return None


def ensure_fcurve(id_data, data_path: str, index: int = 0, group: str | None = None):
    """The F-curve of ``data_path[index]`` on the assigned Action, created if missing."""
    fc = find_fcurve(id_data, data_path, index)
    if fc is not None:
        return fc
    action, slot = _assigned(id_data)
    if not SLOTTED:
        return action.fcurves.new(data_path, index=index, action_group=group or "")
    bag = _channelbag(action, slot, create=True)
    fc = bag.fcurves.new(data_path, index=index)
    if group:
        grp = bag.groups.get(group) or bag.groups.new(group)
        fc.group = grp
    return fc


def set_keys(fc, frames: np.ndarray, values: np.ndarray, interpolation: str = "LINEAR") -> None:
    """Replace the keys of F-curve ``fc`` with (frames[i], values[i]) in one bulk write."""
    frames = np.asarray(frames, np.float32).ravel()
    values = np.asarray(values, np.float32).ravel()
    if frames.shape != values.shape:
        raise ValueError(f"{len(frames)} frames but {len(values)} values")
    points = fc.keyframe_points
    points.clear()
    points.add(len(frames))
    points.foreach_set("co", np.stack([frames, values], 1).ravel())
    points.foreach_set("interpolation", np.full(len(frames), INTERPOLATION[interpolation], np.int32))
    fc.update()  # sorts the keys and computes the handles


def key_values(id_data, data_path: str, frames: np.ndarray, values: np.ndarray, group: str | None = None,
               interpolation: str = "LINEAR") -> list:
    """Key ``data_path`` on ``id_data`` at ``frames`` (F,) with ``values`` (F,) or (F, C) (one
    F-curve per channel ``index``); returns the F-curves."""
    values = np.asarray(values, np.float32)
    if values.ndim == 1:
        values = values[:, None]
    out = []
    for c in range(values.shape[1]):
        fc = ensure_fcurve(id_data, data_path, c, group)
        set_keys(fc, frames, values[:, c], interpolation)
        out.append(fc)
    return out


def key_transform(obj, frames: np.ndarray, *, location: np.ndarray | None = None,
                  rotation_quaternion: np.ndarray | None = None, rotation_euler: np.ndarray | None = None,
                  scale: np.ndarray | None = None, interpolation: str = "LINEAR") -> list:
    """Key an object's transform at ``frames`` (F,): location (F,3), rotation_quaternion (F,4,
    w first; sets rotation_mode to QUATERNION), rotation_euler (F,3, radians) and/or scale (F,3)."""
    out = []
    if rotation_quaternion is not None:
        obj.rotation_mode = "QUATERNION"
    for path, values in (("location", location), ("rotation_quaternion", rotation_quaternion),
                         ("rotation_euler", rotation_euler), ("scale", scale)):
        if values is not None:
            out += key_values(obj, path, frames, values, group="Object Transforms", interpolation=interpolation)
    return out


def shape_key_path(name: str) -> str:
    """The data path of shape key ``name``'s value on its ``bpy.types.Key``."""
    return 'key_blocks["%s"].value' % name.replace("\\", "\\\\").replace('"', '\\"')


def key_shape_keys(key, frames: np.ndarray, weights: np.ndarray, names: Sequence[str],
                   interpolation: str = "LINEAR") -> list:
    """Key shape-key values on ``key`` (``mesh.shape_keys``): ``weights`` (F, K) for ``names`` (K).
    Keys ``key`` must hold every name; the Key needs an Action first (``new_action(key, ...)``)."""
    weights = np.asarray(weights, np.float32)
    if weights.ndim != 2 or weights.shape[1] != len(names):
        raise ValueError(f"weights {weights.shape} do not match {len(names)} shape-key names")
    missing = [n for n in names if n not in key.key_blocks]
    if missing:
        raise ValueError(f"{key.name} has no shape keys {missing[:5]}")
    return [key_values(key, shape_key_path(n), frames, weights[:, k], interpolation=interpolation)[0]
            for k, n in enumerate(names)]


def read_keys(id_data, data_path: str, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(frames (N,), values (N,)) of the keys of ``data_path[index]``; empty arrays if none."""
    fc = find_fcurve(id_data, data_path, index)
    if fc is None:
        return np.zeros(0, np.float32), np.zeros(0, np.float32)
    co = np.zeros(2 * len(fc.keyframe_points), np.float32)
    fc.keyframe_points.foreach_get("co", co)
    co = co.reshape(-1, 2)
    return co[:, 0].copy(), co[:, 1].copy()


__all__ = ["SLOTTED", "new_action", "fcurves", "find_fcurve", "ensure_fcurve", "set_keys", "key_values",
           "key_transform", "shape_key_path", "key_shape_keys", "read_keys"]
