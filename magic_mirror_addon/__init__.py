"""Magic Mirror engine: video to animated 3D caricature (Guo, Jiang, Cai, Zhang).

Pure Python over numpy / scipy / OpenCV. This package never imports bpy; the Blender layer lives
in the sibling package ``operators``.
"""

__version__ = "0.1.0"
