"""Animation data in every Blender the extension supports (4.2 LTS .. 5.0): the F-Curves of an ID's
action (``Action.fcurves`` before slotted Actions, the slot's channel bag after; ``Action.fcurves`` is
gone in 5.0) and fast keying of a whole per-frame series (one keyframe_insert per channel to make
the curve, then all points at once)."""

import bpy
import numpy as np


def fcurves(id_data) -> list:
    """The F-Curves of ``id_data``'s active action (empty if it has none)."""
    ad = getattr(id_data, "animation_data", None)
    action = getattr(ad, "action", None) if ad is not None else None
    if action is None:
        return []
    slot = getattr(ad, "action_slot", None)
    if slot is not None and hasattr(action, "layers"):  # slotted Actions (4.4+)
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
        return list(bag.fcurves) if bag is not None else []
    return list(action.fcurves)


def key_series(id_data, data_path: str, frames: np.ndarray, values: np.ndarray) -> list:
    """Key ``id_data.<data_path>`` on every frame: values (F, n) for the n array components (n = 1:
    a scalar property). Linear interpolation. Returns the F-Curves."""
    frames = np.asarray(frames, np.float32)
    values = np.asarray(values, np.float32).reshape(len(frames), -1)
    n = values.shape[1]
    id_data.keyframe_insert(data_path=data_path, index=-1, frame=float(frames[0]))
    by_key = {(fc.data_path, fc.array_index): fc for fc in fcurves(id_data)}
    curves = []
    for i in range(n):
        fc = by_key[(data_path, i if n > 1 or (data_path, i) in by_key else 0)]
        points = fc.keyframe_points
        if len(points) < len(frames):
            points.add(len(frames) - len(points))
        co = np.stack([frames, values[:, i]], 1).ravel()
        points.foreach_set("co", co)
        points.foreach_set("handle_left", co)
        points.foreach_set("handle_right", co)
        points.foreach_set("interpolation", np.full(len(frames), _LINEAR, np.int32))
        fc.update()
        curves.append(fc)
    return curves


_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
