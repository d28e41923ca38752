"""Face front-end: detection and MediaPipe FaceMesh's 468 landmarks on the CPU through cv2.dnn.

lm = FaceLandmarker()                      # loads the two MediaPipe .tflite models
faces = lm.detect(read_image("me.jpg"))    # static mode: all faces, largest first
tr = FaceTracker(lm)
for rgb in iter_video_frames("me.mp4"):
    face = tr.update(rgb)                  # tracking mode: one face or None per frame
"""

from .landmarker import Face, FaceLandmarker
from .media import MediaError, iter_video_frames, media_kind, read_image, to_rgb8
from .tracker import FaceTracker

__all__ = [
    "Face",
    "FaceLandmarker",
    "FaceTracker",
    "MediaError",
    "iter_video_frames",
    "media_kind",
    "read_image",
    "to_rgb8",
]
