"""Blender-free core of the HiRad add-on: plain Python and numpy, never bpy."""
