"""Solver results -> Blender data: the `hirad_radiosity` color attribute (FLOAT_COLOR, CORNER).

Each corner gets `solver.radiosity_at` (the final gather at the point: outgoing radiance,
emission included, linear,
W sr^-1 m^-2) at the corner moved slightly into its own face
(`scene_data.nudged_corner_points`), so a hard edge keeps each face's own value. Only the
attribute `hirad_radiosity` is created or written; no other attribute is touched.
"""

import numpy as np

from ..core import scene_data

ATTRIBUTE = "hirad_radiosity"


def corner_radiance(result, chunks):
    """{chunk: (L, 3) float64 radiance per loop of that chunk's evaluated mesh}.

    One bulk `radiosity_at` call over the corners of all `chunks`.
    """
    exported = result.exported
    offsets = exported.corner_offsets
    face_ids, points, spans = [], [], []
    start = 0
    for chunk in chunks:
        f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
        c0, c1 = int(offsets[f0]), int(offsets[f1])
        sizes = exported.face_sizes[f0:f1]
        face_ids.append(np.repeat(np.arange(f0, f1, dtype=np.int64), sizes))
        points.append(scene_data.nudged_corner_points(exported.vertices, sizes,
                                                      exported.face_indices[c0:c1]))
        spans.append((chunk, c0, c1, start))
        start += c1 - c0
    if start == 0:
        return {}
    values = result.solver.radiosity_at(np.concatenate(face_ids), np.concatenate(points))
    per_chunk = {}
    for chunk, c0, c1, first in spans:
        loops = exported.corner_loop[c0:c1]
        per_loop = np.zeros((c1 - c0, 3))
        per_loop[loops] = values[first:first + (c1 - c0)]
        per_chunk[chunk] = per_loop
    return per_chunk


def writable_chunks(result, objects):
    """(chunks to write, warnings): writable MESH chunks whose objects still exist, one per
    mesh data-block (linked duplicates share one mesh, so only the first is written)."""
    chunks, warnings, seen = [], [], set()
    for k, source in enumerate(result.exported.sources):
        if source.kind != "MESH":
            continue
        obj = objects.get(source.name)
        if obj is None or obj.type != "MESH":
            warnings.append(f"object '{source.name}' is gone; not baked")
            continue
        if not source.writable:
            warnings.append(f"object '{source.name}': its modifiers change the topology, so "
                            f"corner colors cannot be written to its mesh")
            continue
        if obj.data.name in seen:
            warnings.append(f"object '{source.name}' shares mesh '{obj.data.name}' with an "
                            f"object baked already; not baked twice")
            continue
        seen.add(obj.data.name)
        chunks.append(k)
    return chunks, warnings


def write_color_attribute(mesh, rgb: np.ndarray):
    """Writes (L, 3) linear colors into `hirad_radiosity` (created or replaced if its type or
    domain differ) and makes it the active color attribute. Returns the attribute."""
    existing = mesh.attributes.get(ATTRIBUTE)
    if existing is not None and (existing.data_type != "FLOAT_COLOR"
                                 or existing.domain != "CORNER"):
        mesh.attributes.remove(existing)
        existing = None
    attribute = existing or mesh.color_attributes.new(ATTRIBUTE, "FLOAT_COLOR", "CORNER")
    rgba = np.ones((len(rgb), 4), np.float32)
    rgba[:, :3] = rgb
    attribute.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attribute
    mesh.update()
    return attribute


def bake_vertex_colors(result, objects):
    """Writes every writable object's corner radiance. Returns (objects written, warnings)."""
    chunks, warnings = writable_chunks(result, objects)
    values = corner_radiance(result, chunks)
    written = 0
    for chunk in chunks:
        mesh = objects[result.exported.sources[chunk].name].data
        if len(mesh.loops) != len(values[chunk]):
            warnings.append(f"mesh '{mesh.name}' changed since the solve; not baked")
            continue
        write_color_attribute(mesh, values[chunk])
        written += 1
    return written, warnings
