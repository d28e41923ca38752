"""Track: footage of the enrolled person -> keyframes on the head's 46 shape keys and its transform.

Source: a video file, a Movie Clip, or the active movie strip of the Video Sequencer (its file,
frame range and offset). The engine (``magic_mirror_addon.track``) is a generator of per-frame
results; in the UI a timer steps it with a progress bar and Esc stops it (the finished frames
are keyed as a shorter take); without an event loop (scripts, tests) it runs to the end at once.
Each take gets a new Action named after the footage file (its name without the extension, whatever
the source; older ones are kept, with a fake user), and a camera "<clip> Camera" with the footage's
focal length zoomed to the head's crop of the footage (the head fills the frame) and the clip as its
background, lined up, so in the camera view the head sits on the face. The
scene's frame rate is set to the footage's, so that every keyed frame shows the video frame that was
tracked (a Movie Clip's start frame and offset and a strip's start and trim are respected).
Footage of someone other than the enrolled person is refused (nothing keyed) unless the Performer
is "Someone else" (retargeting). "Apply ARKit CSV..." does the same from a Live Link Face CSV.

``key_take(head_obj, take, context, name)`` and ``add_take_camera(...)`` are plain functions for
other tools (bake) and scripts.
"""

from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy.types import Operator

from . import animation
from .common import ENROLLMENT_PROPERTY

VIDEO_GLOB = "*.mp4;*.mov;*.avi;*.mkv;*.webm;*.m4v;*.mpg;*.mpeg;*.ogv"
FRAMES_PER_TICK = 8
CROP_PROPERTY = "magic_mirror_crop"  # (x0, y0, width, height) of the footage the take camera shows


def _engine():
    from ..magic_mirror_addon import track

    return track


def key_take(head_obj, take, context=None, name: str = "Take", frame_start: float | None = None):
    """Key ``take`` on ``head_obj``: its 46 shape-key values and its location / rotation, one key per
    video frame mapped to the scene's frame rate (``frame_start``: the scene frame of the video's
    frame 0, default the current frame), in new Actions ("<name>" on the object, and
    "<name> Expressions" on its shape keys: Blender keys those on their own datablock), and each
    eyeball's gaze on the object's GAZE_YAW / GAZE_PITCH properties (the eyeballs' drivers). Returns
    the object's Action. Earlier Actions are kept (fake user); nothing is replaced."""
    import numpy as np

    track = _engine()
    context = context or bpy.context
    scene = context.scene
    keys = head_obj.data.shape_keys
    if keys is None:
        raise ValueError(f'"{head_obj.name}" has no shape keys: use the head made by Enroll or Add Template Head')
    names = list(take.expression_names) or [b.name for b in keys.key_blocks[1:]]
    missing = [n for n in names if n not in keys.key_blocks]
    if missing:
        raise ValueError(f'"{head_obj.name}" lacks the shape keys {", ".join(missing[:5])}: use an enrolled head')
    fps = scene.render.fps / scene.render.fps_base
    start = scene.frame_current if frame_start is None else frame_start
    frames = track.scene_frames(take, start, fps)
    loc, rot = track.head_world(take)
    action = animation.new_action(head_obj, name)  # the previous Action is kept (fake user)
    action.use_fake_user = True
    head_obj.rotation_mode = "XYZ"
    animation.key_transform(head_obj, frames, location=loc, rotation_euler=rot)
    key_action = animation.new_action(keys, f"{name} Expressions")
    key_action.use_fake_user = True
    animation.key_shape_keys(keys, frames, np.asarray(take.weights, np.float32), names)
    from .eyes import GAZE_PITCH, GAZE_YAW

    for side in (0, 1):  # the eyeballs' drivers read these (operators/eyes.py)
        for axis, prop in ((0, GAZE_YAW[side]), (1, GAZE_PITCH[side])):
            head_obj[prop] = float(take.gaze[0, side, axis])
            animation.key_values(head_obj, f'["{prop}"]', frames, np.asarray(take.gaze[:, side, axis], np.float32),
                                 group="Gaze")
    scene.frame_start = min(scene.frame_start, int(np.floor(frames[0])))
    scene.frame_end = max(scene.frame_end, int(np.ceil(frames[-1])))
    return action


def add_take_camera(take, context=None, name: str = "Take", clip=None, frame_start: float | None = None,
                    frame_head: bool = True):
    """A camera "<name> Camera" at the origin looking along +Y with the take's intrinsics cropped to
    the head (``track.head_crop``: a zoom about the crop, so the head fills the frame while every
    point keeps its keyed place), the clip (a MovieClip or None) as its background, scaled and
    moved so that it still lines up with the head; made the scene camera. The crop, in footage
    pixels (x0, y0, width, height), is kept on the camera as ``magic_mirror_crop``; ``frame_head``
    False keeps the whole footage (rendering footage from a take). Returns the camera object."""
    from mathutils import Matrix

    track = _engine()
    context = context or bpy.context
    scene = context.scene
    w, h = int(take.image_size[0]), int(take.image_size[1])
    crop = track.head_crop(take) if frame_head else (0.0, 0.0, float(w), float(h))
    data = bpy.data.cameras.new(f"{name} Camera")
    for attr, value in track.camera_lens(track.crop_intrinsics(take.K, crop, w), w, h).items():
        setattr(data, attr, value)
    data.clip_start, data.clip_end = 0.01, 100.0
    cam = bpy.data.objects.new(f"{name} Camera", data)
    cam.matrix_world = Matrix(track.camera_world_matrix().tolist())
    cam[CROP_PROPERTY] = [float(c) for c in crop]
    collection = getattr(context, "collection", None) or scene.collection
    collection.objects.link(cam)
    if clip is not None:
        bg = data.background_images.new()
        bg.source = "MOVIE_CLIP"
        bg.clip = clip
        bg.alpha = 1.0
        bg.frame_method = "STRETCH"
        if w and h:
            bg.offset, bg.scale = track.background_fit(crop, w, h)
        data.show_background_images = True
    if w and h:
        scene.render.resolution_x, scene.render.resolution_y = w, h
        scene.render.resolution_percentage = 100
    scene.camera = cam
    return cam


def _active_head(context):
    obj = context.active_object
    if obj is None or obj.type != "MESH" or obj.data.shape_keys is None:
        raise ValueError("select the enrolled head (made by Enroll or Add Template Head) first")
    return obj


def match_scene_fps(scene, fps: float) -> None:
    """Set the scene's frame rate to the footage's (29.97 as 30 / 1.001), so one video frame is one
    scene frame: a Movie Clip or movie strip then shows, at each keyed frame, the frame tracked."""
    if fps <= 0:
        return
    whole = max(1, int(round(fps)))
    scene.render.fps = whole
    scene.render.fps_base = whole / float(fps)


def _source_from_strip(context):
    ed = context.scene.sequence_editor
    strip = getattr(ed, "active_strip", None) if ed else None
    if strip is None or strip.type != "MOVIE":
        raise ValueError("the Video Sequencer has no active movie strip: select one, or pick a video file")
    path = Path(bpy.path.abspath(strip.filepath))
    return path, float(strip.frame_start), int(strip.frame_offset_start), int(strip.frame_final_duration)


def _clip(context, name: str):
    if name:
        clip = bpy.data.movieclips.get(name)
        if clip is None:
            raise ValueError(f'there is no Movie Clip "{name}"')
        return clip
    space = getattr(context, "space_data", None)
    clip = getattr(space, "clip", None)
    if clip is None:  # never a guess among the .blend's clips
        raise ValueError("name the Movie Clip to track (or run Track from the Movie Clip Editor showing it)")
    return clip


class MAGIC_MIRROR_OT_track(Operator):
    """Track a video of the person: keyframes on the 46 expression shape keys and the head transform"""

    bl_idname = "magic_mirror.track"
    bl_label = "Track"
    bl_description = "Track a video of the person: keyframes on the 46 expression shape keys and the head transform"
    bl_options = {"REGISTER", "UNDO"}

    source: EnumProperty(
        name="Source",
        items=[("FILE", "Video File", "A video file picked in the file browser"),
               ("CLIP", "Movie Clip", "A Movie Clip of this .blend (the Clip Editor's, or the named one)"),
               ("STRIP", "Sequencer Strip", "The active movie strip of the Video Sequencer (its range and offset)")],
        default="FILE")
    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default=VIDEO_GLOB, options={"HIDDEN"})
    filter_movie: BoolProperty(default=True, options={"HIDDEN"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})
    clip_name: StringProperty(name="Movie Clip", default="", description="Movie Clip to track (empty: the Clip Editor's)")
    use_flow: BoolProperty(name="Optical Flow", default=False,
                           description="Also match the head's texture to the footage (E_flow): steadier pose, slower")
    add_camera: BoolProperty(name="Add Camera", default=True,
                             description="Add a camera with the footage's focal length and the clip as background")
    performer: EnumProperty(
        name="Performer",
        items=[("ENROLLED", "The Enrolled Person", "The footage shows the person this head was enrolled from"),
               ("OTHER", "Someone Else", "Retarget: fit the performer's own face from the footage and drive this "
                                         "head with their expressions and head motion")],
        default="ENROLLED")

    def invoke(self, context, event):
        if self.source == "FILE" and not self.filepath:
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def _prepare(self, context):
        """(path, label, scene frame of video frame 0, first frame, frame count or None, clip); the
        scene's frame rate is set to the footage's first, so frames below are scene = video frames."""
        track = _engine()
        if self.source == "STRIP":
            path = _source_from_strip(context)[0]
        elif self.source == "CLIP":
            clip = _clip(context, self.clip_name)
            path = Path(bpy.path.abspath(clip.filepath))
        else:
            if not self.filepath:
                raise ValueError("pick a video file")
            path = Path(bpy.path.abspath(self.filepath))
        if not path.is_file():
            raise ValueError(f"{path} does not exist: pick a video file")
        fps = track.video_info(path)[0]
        match_scene_fps(context.scene, fps)
        label = path.stem  # one naming rule for the take's Actions and camera, whatever the source
        if self.source == "STRIP":
            path, frame_start, offset, duration = _source_from_strip(context)
            clip = bpy.data.movieclips.load(str(path), check_existing=True)
            return path, label, frame_start, offset, duration, clip
        if self.source == "CLIP":
            # scene frame f shows video frame f - frame_start + frame_offset (Blender's clip user)
            return path, label, float(clip.frame_start - clip.frame_offset), int(clip.frame_offset), None, clip
        clip = bpy.data.movieclips.load(str(path), check_existing=True) if self.add_camera else None
        if clip is not None:
            clip.frame_start = int(context.scene.frame_current)
        return path, label, float(context.scene.frame_current), 0, None, clip

    def execute(self, context):
        try:
            track = _engine()
        except ImportError as exc:
            self.report({"ERROR"}, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
            return {"CANCELLED"}
        try:
            self._head = _active_head(context)
            path, self._label, self._frame0, first, count, self._clip = self._prepare(context)
            enrollment = self._head.get(ENROLLMENT_PROPERTY)
            model = track.subject_model(enrollment) if enrollment else track.template_model()
        except (ValueError, OSError, RuntimeError, track.TrackError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._info = track.TrackInfo()
        self._model = model
        if self.performer == "OTHER":
            model = track.template_model()  # the performer's shape is fitted once the footage is read
        self._track_model = model
        fps, total = track.video_info(path)
        fps = fps if fps > 0 else 30.0
        start = first / fps
        end = (first + count) / fps if count else None
        self._first = first
        self._total = max((count or (total - first)), 1)
        self._results, self._error = [], None
        self._gen = track.track_video(path, model, start=start, end=end, info=self._info,
                                      flow=self.use_flow and model.texture is not None)
        self._path = path
        wm = context.window_manager
        wm.progress_begin(0, 100)
        if bpy.app.background or context.window is None:
            self._step(10**9)
            return self._finish(context)
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _step(self, n: int) -> bool:
        """Advance the engine by up to n frames; True when it is done."""
        track = _engine()
        try:
            for _ in range(n):
                self._results.append(next(self._gen))
        except StopIteration:
            return True
        except track.TrackError as exc:
            self._error = exc
            return True
        return False

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._gen.close()
            self._cancelled = True
            return self._stop(context)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        done = self._step(FRAMES_PER_TICK)
        fraction = min(len(self._results) / self._total, 1.0)
        context.window_manager.progress_update(int(round(100 * fraction)))
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(f"Magic Mirror: tracked {len(self._results)} of {self._total} frames "
                                      f"({100 * fraction:.0f}%), Esc to stop")
        if not done:
            return {"RUNNING_MODAL"}
        return self._stop(context)

    def _stop(self, context):
        context.window_manager.event_timer_remove(self._timer)
        return self._finish(context)

    def _finish(self, context):
        track = _engine()
        context.window_manager.progress_end()
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(None)
        if not self._results:
            self.report({"ERROR"}, str(self._error or f"{self._path}: no frame could be tracked"))
            return {"CANCELLED"}
        from ..magic_mirror_addon.head import load_head
        from ..magic_mirror_addon.track.identity import check_footage, retarget

        info = self._info
        someone_else = self.performer == "OTHER"
        try:  # someone else's face (without retargeting) or no face at all: an error, nothing keyed
            check_footage(self._results, self._track_model, info.K, self._label, retarget=someone_else)
        except track.TrackError as exc:
            self.report({"ERROR"}, str(exc).replace("--retarget", "Performer: Someone Else"))
            return {"CANCELLED"}
        results = self._results
        if someone_else:
            results, _ = retarget(self._path, results, load_head(), info.K)
        take = track.take_from_frames(results, info.fps, info.K, info.image_size, str(self._path),
                                      load_head().expression_names)
        key_take(self._head, take, context, self._label, self._frame0)
        cam = add_take_camera(take, context, self._label, self._clip) if self.add_camera else None
        from .bake import clear_view  # the startup cube holds the take camera and the head: hidden, kept
        points = [self._head.matrix_world.translation.copy()] + ([cam.matrix_world.translation.copy()] if cam else [])
        notes = clear_view(context, points, keep=[self._head, cam], hide_lights=False)
        context.view_layer.objects.active = self._head
        lost = int((~take.valid).sum())
        msg = (f'Tracked {take.n_frames} frames of "{self._label}" onto "{self._head.name}" '
               f"({lost} without the face, interpolated; intrinsics {info.intrinsics_source})")
        for note in notes:
            self.report({"WARNING"}, note)
        if getattr(self, "_cancelled", False):
            self.report({"WARNING"}, f"Stopped: {msg}")
        elif self._error is not None:
            self.report({"WARNING"}, f"{self._error}. {msg}")
        else:
            self.report({"INFO"}, msg)
        return {"FINISHED"}


class MAGIC_MIRROR_OT_apply_arkit_csv(Operator):
    """Key the active head from a Live Link Face CSV (ARKit blendshapes and head rotation), no video needed"""

    bl_idname = "magic_mirror.apply_arkit_csv"
    bl_label = "Apply ARKit CSV..."
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})
    fps: bpy.props.FloatProperty(name="Frame Rate", default=0.0, min=0.0,
                                 description="The recording's frame rate (0: from its timecodes, else 60)")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        track = _engine()
        from ..magic_mirror_addon.head import load_head

        try:
            head_obj = _active_head(context)
            head = load_head()
            path = Path(bpy.path.abspath(self.filepath))
            take = track.read_arkit_csv(path, head.expression_to_arkit, head.arkit_names, fps=self.fps or None,
                                        expression_names=head.expression_names)
            key_take(head_obj, take, context, path.stem)
        except (ValueError, OSError, track.TrackError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f'Applied {take.n_frames} frames of "{path.name}" to "{head_obj.name}"')
        return {"FINISHED"}


classes = (MAGIC_MIRROR_OT_track, MAGIC_MIRROR_OT_apply_arkit_csv)
