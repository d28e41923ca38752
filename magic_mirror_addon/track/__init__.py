"""Track: footage of the enrolled person -> a take (head pose + 46 expression weights per frame).

    from magic_mirror_addon.track import subject_model, track_video, take_from_frames, save_take
    model = subject_model("subjects/anna")
    results = list(track_video("clip.mp4", model))          # a generator: one FrameResult per frame
    take = take_from_frames(results, info.fps, info.K, info.image_size)
"""

from ..face.media import video_info
from .arkit_csv import read_arkit_csv, write_arkit_csv
from .errors import TrackCancelled, TrackError
from .model import TrackModel, make_model, subject_model, template_model
from .pipeline import FrameResult, TrackInfo, resolve_frames, track_frames, track_video
from .scene import background_fit, camera_lens, camera_world_matrix, crop_intrinsics, head_crop, head_world, scene_frames
from .solve import Params, Solver
from .take import Take, load_take, save_take, take_from_frames

__all__ = ["video_info", "read_arkit_csv", "write_arkit_csv", "TrackCancelled", "TrackError", "TrackModel",
           "make_model", "subject_model", "template_model", "FrameResult", "TrackInfo", "resolve_frames", "track_frames", "track_video",
           "background_fit", "camera_lens", "camera_world_matrix", "crop_intrinsics", "head_crop", "head_world", "scene_frames", "Params", "Solver", "Take", "load_take",
           "save_take", "take_from_frames"]
