"""File-name extensions of the pictures and videos the file pickers offer, in one place.

Reading goes by content (``face/media.py``), not by extension; these lists only filter file
browsers and sort a selection into photos and videos. This module imports nothing, so the Blender
layer can use it before the engine's libraries are loaded.
"""

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp", ".jp2", ".exr", ".hdr", ".pbm", ".pgm",
                    ".ppm")
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
