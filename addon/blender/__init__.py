"""Blender glue of HiRad: bpy -> arrays (export), arrays -> bpy (bake, preview), operators,
the sidebar and app handlers. Dependencies point one way: this package uses ../core, never
the reverse.

`CLASSES`-style registration per module: each module in `MODULES` has register() and
unregister(); later parts of the add-on (update_lights, bake_lightmaps) add their module here.
"""

from . import handlers, operators, ops_lightmaps, ops_lights, ops_sequence, properties, ui

MODULES = [properties, operators, ui, handlers, ops_lights, ops_lightmaps, ops_sequence]


def register():
    for module in MODULES:
        module.register()


def unregister():
    from .session import SESSION

    for module in reversed(MODULES):
        module.unregister()
    SESSION.clear()
