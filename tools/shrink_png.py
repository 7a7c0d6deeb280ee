"""blender -b -P tools/shrink_png.py -- FILE...: each PNG scaled to half its size in place
(tools/screenshots.sh: the README's pictures stay small)."""

import sys

import bpy

for path in sys.argv[sys.argv.index("--") + 1:]:
    image = bpy.data.images.load(path)
    width, height = image.size
    image.scale(width // 2, height // 2)
    image.filepath_raw = path
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)
