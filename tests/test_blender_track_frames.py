"""Keys on the right frames from a Movie Clip source (real headless bpy, the installed extension): 30 fps
footage in a 24 fps scene, the clip starting at scene frame 5 with its first 2 frames skipped
(``frame_offset``). The scene takes the footage's rate, and at every keyed frame the clip shows the
video frame that frame's key was tracked from: the clip's pixels are read through the compositor
(a Movie Clip node rendered at that scene frame) and matched to the decoded video frames."""

from __future__ import annotations

import numpy as np
import pytest

from track_helpers import performance as _performance


@pytest.fixture(scope="module")
def performance():
    return _performance()


def _keyed_frames(obj) -> list[float]:
    ad = obj.animation_data
    action = ad.action
    if hasattr(action, "layers") and len(action.layers):
        fcurves = action.layers[0].strips[0].channelbag(ad.action_slot).fcurves
    else:
        fcurves = action.fcurves
    fc = next(f for f in fcurves if f.data_path == "location" and f.array_index == 0)
    return [k.co[0] for k in fc.keyframe_points]


def _show_clip(bpy, clip) -> None:
    """The scene's render becomes the clip's frame: a compositor with only a Movie Clip node."""
    scene = bpy.context.scene
    if hasattr(scene, "compositing_node_group"):  # Blender 5.0: the compositor is a node group
        tree = bpy.data.node_groups.new("Clip Frame", "CompositorNodeTree")
        scene.compositing_node_group = tree
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        out = tree.nodes.new("NodeGroupOutput")
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        for n in list(tree.nodes):
            tree.nodes.remove(n)
        out = tree.nodes.new("CompositorNodeComposite")
    node = tree.nodes.new("CompositorNodeMovieClip")
    node.clip = clip
    tree.links.new(node.outputs["Image"], out.inputs[0])
    scene.render.use_compositing = True
    scene.render.use_sequencer = False
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x, scene.render.resolution_y = clip.size[0], clip.size[1]
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"


def _shown_frame(bpy, tmp_path, frame: int, video_frames: list) -> int:
    from magic_mirror_addon.face import read_image

    scene = bpy.context.scene
    scene.frame_set(frame)
    scene.render.filepath = str(tmp_path / f"clip_{frame}.png")
    bpy.ops.render.render(write_still=True)
    img = read_image(scene.render.filepath).astype(np.float32)
    return int(np.argmin([np.abs(img - v.astype(np.float32)).mean() for v in video_frames]))


def test_keys_land_on_the_frames_the_movie_clip_shows(magic_mirror, performance, tmp_path):
    bpy = magic_mirror
    from magic_mirror_addon.face import iter_video_frames
    from magic_mirror_addon.performance import write_mp4

    rendered, _ = performance
    video = write_mp4(tmp_path / "clip30.mp4", rendered.frames, 30.0)
    frames = list(iter_video_frames(video))
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    head = bpy.context.view_layer.objects.active
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    clip = bpy.data.movieclips.load(str(video))
    clip.frame_start, clip.frame_offset = 5, 2
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name) == {"FINISHED"}
    assert scene.render.fps / scene.render.fps_base == pytest.approx(30.0)
    assert head.animation_data.action.name.startswith("clip30")  # the file's stem
    keyed = _keyed_frames(head)
    n = len(frames) - 2  # video frames 2.. are tracked
    assert keyed == pytest.approx([5.0 + i for i in range(n)])
    _show_clip(bpy, clip)
    for j in (0, n // 2, n - 1):
        assert _shown_frame(bpy, tmp_path, int(keyed[j]), frames) == 2 + j, j
